"""Ctrl-C and SIGTERM stop a run with a checkpoint, one line and a non-zero status; resume continues bit-exact."""
import signal
import time

import pytest
import torch

from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer, TrainingInterrupted
from tests.helpers import assert_identical, csv_rows, run_cli, start_cli, tensorboard_scalars, without_config
from tests.trainers.test_resume_state import SHORT


class _StopAfter:
    """Stands for a StopRequest whose signal arrives after ``checks`` looks at it (mid-run, between checkpoints)."""

    def __init__(self, checks: int) -> None:
        self.checks, self.signal_name = checks, "SIGTERM"

    @property
    def requested(self) -> bool:
        self.checks -= 1
        return self.checks < 0


@pytest.mark.integration
def test_a_stop_between_checkpoints_saves_last_pt_and_resume_is_bit_identical(compose_config, tmp_path):
    torch.set_num_threads(1)
    cfg = compose_config(*SHORT)
    reference = MADDPGTrainer(cfg, tmp_path / "ref")
    reference.train()
    reference.logger.close()

    stopped = MADDPGTrainer(cfg, tmp_path / "cut")
    with pytest.raises(TrainingInterrupted, match="stopped by SIGTERM at episode 60") as caught:
        stopped.train(stop=_StopAfter(checks=184))  # 3 batches of 60-step episodes (60 episodes), then 4 steps
    stopped.logger.close()
    # the stop fell inside an episode batch, after the periodic checkpoint at 60: last.pt is the stop's own
    payload = load_checkpoint(caught.value.checkpoint)
    assert payload["counters"]["env_steps"] == 184 and payload["counters"]["episodes"] == 60

    resumed_cfg = cfg.copy()
    resumed_cfg.resume = str(tmp_path / "cut")
    resumed = MADDPGTrainer(resumed_cfg, tmp_path / "cut", resume=payload)
    resumed.train()
    resumed.logger.close()
    ref = load_checkpoint(tmp_path / "ref" / "checkpoints" / "last.pt")
    cut = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    assert ref["counters"]["episodes"] == 100
    assert_identical(without_config(ref), without_config(cut))
    assert csv_rows(tmp_path / "ref") == csv_rows(tmp_path / "cut")


RUN = ["experiment=smoke", "env=free", "train.episodes=200", "train.checkpoint_every=20", "train.eval_every=40",
       "train.figure_every=1000", "train.progress=false", "logger=tensorboard"]


def _signalled_run(run_dir, number):
    """The run, sent ``number`` once its second periodic checkpoint exists (mid-run)."""
    proc = start_cli("flock_torchrl.train", *RUN, f"hydra.run.dir={run_dir}")
    second = run_dir / "checkpoints" / "episode_0000040.pt"
    start = time.time()
    while not second.exists() and proc.poll() is None and time.time() - start < 300:
        time.sleep(0.02)
    proc.send_signal(number)
    done = proc.wait(timeout=120)
    return done.returncode, done.stderr


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """The uninterrupted run, once for both signals."""
    ref = tmp_path_factory.mktemp("uninterrupted")
    run_cli("flock_torchrl.train", *RUN, f"hydra.run.dir={ref}")
    return ref


@pytest.mark.integration
@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGINT])
def test_a_signalled_cli_run_saves_says_one_line_exits_nonzero_and_resumes_exactly(tmp_path, number, reference_run):
    cut, ref = tmp_path / "cut", reference_run
    status, err = _signalled_run(cut, number)
    assert status == 128 + number, err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    last_line = [line for line in err.splitlines() if line.strip()][-1]
    assert last_line.startswith(f"stopped by {signal.Signals(number).name} at episode "), err[-2000:]
    assert last_line.endswith(f"continue with `flock-train resume={cut}`")
    assert 40 <= load_checkpoint(cut / "checkpoints" / "last.pt")["counters"]["episodes"] < 200

    run_cli("flock_torchrl.train", f"resume={cut}", "train.progress=false")
    expected = load_checkpoint(ref / "checkpoints" / "last.pt")
    assert expected["counters"]["episodes"] == 200
    assert_identical(without_config(expected), without_config(load_checkpoint(cut / "checkpoints" / "last.pt")))
    assert tensorboard_scalars(cut) == tensorboard_scalars(ref)
