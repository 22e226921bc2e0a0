"""A trainer rebuilt from a checkpoint continues the run exactly: same weights, buffer, sampler, counters, logs."""
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer
from tests.helpers import assert_identical, csv_rows, without_config

# A short run: 20 envs finish 20 episodes per batch; checkpoints every 20 episodes, evaluations every 40.
SHORT = ["experiment=smoke", "env=free", "train.episodes=100", "train.checkpoint_every=20", "train.eval_every=40",
         "train.figure_every=1000", "train.progress=false", "logger=csv", "algorithm.learning_starts=600"]


class _Killed(Exception):
    """Stands for a SIGKILL right after a checkpoint."""








def _train(cfg, run_dir: Path, kill_after_saves: int | None = None, resume: dict | None = None) -> None:
    trainer = MADDPGTrainer(cfg, run_dir, resume=resume)
    if kill_after_saves is not None:
        save, count = trainer.save, [0]

        def save_then_die():
            path = save()
            count[0] += 1
            if count[0] == kill_after_saves:
                raise _Killed
            return path

        trainer.save = save_then_die
    try:
        trainer.train()
    except _Killed:
        # what the killed process logged after its checkpoint, as if it had run on a little
        trainer.logger.log_scalars({"train/episode_return": 123.0}, step=trainer.counters.episodes + 20)
    trainer.logger.close()


@pytest.mark.integration
@pytest.mark.parametrize("kill_after_saves", [2, 3])
def test_resumed_trainer_ends_bit_identical_to_the_uninterrupted_run(compose_config, tmp_path, kill_after_saves):
    torch.set_num_threads(1)
    cfg = compose_config(*SHORT)
    _train(cfg, tmp_path / "ref")
    _train(cfg, tmp_path / "cut", kill_after_saves=kill_after_saves)
    payload = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    assert payload["counters"]["episodes"] == 20 * kill_after_saves
    resumed_cfg = cfg.copy()
    resumed_cfg.resume = str(tmp_path / "cut")
    _train(resumed_cfg, tmp_path / "cut", resume=payload)

    ref = load_checkpoint(tmp_path / "ref" / "checkpoints" / "last.pt")
    cut = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    assert ref["counters"]["episodes"] == 100 and ref["counters"]["update_rounds"] > 0
    assert_identical(without_config(ref), without_config(cut))
    assert_identical(load_checkpoint(tmp_path / "ref" / "checkpoints" / "best.pt")["loss"],
                     load_checkpoint(tmp_path / "cut" / "checkpoints" / "best.pt")["loss"])
    assert csv_rows(tmp_path / "ref") == csv_rows(tmp_path / "cut")
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").glob("episode_*.pt")) == [
        "episode_0000080.pt", "episode_0000100.pt"]


def test_checkpoint_holds_the_state_the_loop_reads_next(compose_config, tmp_path):
    cfg = compose_config(*SHORT, "train.episodes=20")
    trainer = MADDPGTrainer(cfg, tmp_path)
    trainer.train()
    payload = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    rebuilt = MADDPGTrainer(cfg, tmp_path / "other", resume=payload)
    # the observation acted on next and the env's state and generator come back as they were, without a reset
    assert (rebuilt.observation == trainer.observation).all()
    assert torch.equal(rebuilt.env._pos, trainer.env._pos) and torch.equal(rebuilt.env._steps, trainer.env._steps)
    assert torch.equal(rebuilt.env.rng.get_state(), trainer.env.rng.get_state())
    assert rebuilt.best_rule.reference == trainer.best_rule.reference and rebuilt.best_rule.reference is not None
    assert OmegaConf.to_container(rebuilt.cfg) == OmegaConf.to_container(cfg)
