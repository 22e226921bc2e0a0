"""Bad settings fail at compose / validate time with a one-line error that names the value (and the fix)."""
import pytest
import torch
from hydra.errors import ConfigCompositionException

from flock_torchrl.config import validate_config

from tests.helpers import run_cli


def one_line_error(compose_config, *overrides: str) -> str:
    with pytest.raises(ValueError) as info:
        validate_config(compose_config(*overrides))
    message = str(info.value)
    assert "\n" not in message
    return message


def test_a_replay_smaller_than_a_batch_is_refused(compose_config):
    message = one_line_error(compose_config, "experiment=smoke", "replay.capacity=32")
    assert "replay.capacity=32 is smaller than algorithm.batch_size=64" in message
    assert "raise replay.capacity" in message


@pytest.mark.integration
def test_flock_train_stops_before_training_with_a_replay_smaller_than_a_batch(tmp_path):
    proc = run_cli("flock_torchrl.train", "experiment=smoke", "logger=none", "replay.capacity=32",
                   f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode == 2 and "replay.capacity=32" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "checkpoints").exists()


def test_negative_keep_checkpoints_is_refused(compose_config):
    assert "train.keep_checkpoints=-1 must be >= 0" in one_line_error(compose_config, "train.keep_checkpoints=-1")


def test_zero_keep_checkpoints_is_allowed(compose_config):
    validate_config(compose_config("train.keep_checkpoints=0"))


def test_a_negative_noise_anneal_fraction_is_refused(compose_config):
    message = one_line_error(compose_config, "algorithm.noise.anneal_fraction=-1")
    assert message == "algorithm.noise.anneal_fraction must be in [0, 1] (a fraction of train.episodes), got -1.0"


def test_learning_starts_below_the_batch_size_is_refused(compose_config):
    message = one_line_error(compose_config, "algorithm.learning_starts=100")
    assert message == "algorithm.learning_starts=100 must be >= algorithm.batch_size=1024"


def test_cuda_without_a_gpu_is_refused(compose_config, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    message = one_line_error(compose_config, "device=cuda")
    assert "device='cuda'" in message and "no CUDA GPU" in message and "device=cpu" in message


def test_an_unknown_device_is_refused(compose_config):
    assert "device='gpu' is not a torch device" in one_line_error(compose_config, "device=gpu")


def test_the_env_base_file_is_not_a_choice(compose_config):
    with pytest.raises(ConfigCompositionException) as info:
        compose_config("env=_base")
    message = str(info.value)
    assert "env/_base" in message and "static" in message and "_base\n" not in message.split("options", 1)[-1]
