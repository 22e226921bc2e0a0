"""A last.pt written with train.save_buffer=false resumes only when asked, and says what it does not restore."""
import pytest
import torch

from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.trainers.maddpg_trainer import MADDPGTrainer
from tests.helpers import run_cli
from tests.train.test_resume_overrides import _compose, resumed_config
from tests.trainers.test_resume_state import SHORT


@pytest.fixture
def bufferless_run(compose_config, tmp_path):
    """A 40-episode run whose last.pt holds no replay buffer."""
    cfg = compose_config(*SHORT, "train.episodes=40", "train.save_buffer=false")
    trainer = MADDPGTrainer(cfg, tmp_path)
    trainer.train()
    trainer.logger.close()
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["replay"] is None
    return tmp_path


def _resume(run_dir, *overrides):
    command = [f"resume={run_dir}", *overrides]
    cfg, choices = _compose(*command)
    return resumed_config(cfg, command, choices)


def test_a_bufferless_resume_is_refused_naming_the_way_to_ask_for_it(bufferless_run):
    with pytest.raises(ValueError) as error:
        _resume(bufferless_run, "train.episodes=80")
    message = str(error.value)
    assert message.startswith(f"{str(bufferless_run / 'checkpoints' / 'last.pt')!r} holds no replay buffer")
    assert "train.resume_without_buffer=true" in message and "\n" not in message


def test_asked_for_it_resumes_everything_but_the_buffer(bufferless_run):
    cfg, payload = _resume(bufferless_run, "train.episodes=80", "train.resume_without_buffer=true")
    trainer = MADDPGTrainer(cfg, bufferless_run, resume=payload)
    assert len(trainer.buffer) == 0 and trainer.counters.episodes == 40
    for name, value in payload["loss"].items():
        assert torch.equal(trainer.loss.state_dict()[name], value), name
    trainer.train()
    trainer.logger.close()
    assert load_checkpoint(bufferless_run / "checkpoints" / "last.pt")["counters"]["episodes"] == 80


@pytest.mark.integration
def test_the_cli_refusal_is_one_line_and_leaves_the_run_as_it_was(bufferless_run):
    before = (bufferless_run / "checkpoints" / "last.pt").read_bytes()
    proc = run_cli("flock_torchrl.train", f"resume={bufferless_run}", "train.episodes=80", check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and lines[-1].startswith("error: ") and "holds no replay buffer" in lines[-1]
    assert "Traceback" not in proc.stderr
    assert (bufferless_run / "checkpoints" / "last.pt").read_bytes() == before


@pytest.fixture
def finished_without_buffer(compose_config, tmp_path):
    """A 40-episode run with train.final_buffer=false: it held its buffer until the end."""
    cfg = compose_config(*SHORT, "train.episodes=40", "train.final_buffer=false")
    trainer = MADDPGTrainer(cfg, tmp_path)
    holds_before_the_end = trainer._buffer_in_last()
    trainer.train()
    trainer.logger.close()
    return tmp_path, holds_before_the_end, trainer._buffer_in_last()


def test_final_buffer_false_keeps_the_buffer_until_the_run_finishes(finished_without_buffer):
    run_dir, before, after = finished_without_buffer
    assert before and not after
    assert load_checkpoint(run_dir / "checkpoints" / "last.pt")["replay"] is None


def test_a_finished_bufferless_run_resumes_as_finished_and_refuses_extension(finished_without_buffer):
    run_dir, _, _ = finished_without_buffer
    cfg, payload = _resume(run_dir, "train.episodes=40")  # nothing left to train: no buffer needed
    assert payload["counters"]["episodes"] == 40 and cfg.train.episodes == 40
    with pytest.raises(ValueError, match="finished with train.final_buffer=false"):
        _resume(run_dir, "train.episodes=80")
