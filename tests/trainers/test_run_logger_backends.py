"""RunLogger's backends: CSV files through TorchRL's logger, nothing for "none", a clear error for anything else."""
import pytest

from flock_torchrl.trainers.run_logger import RunLogger


def test_csv_writes_one_row_per_logged_step(tmp_path):
    run = RunLogger("csv", tmp_path)
    run.log_scalars({"eval/success": 0.5}, step=10)
    run.log_scalars({"eval/success": 0.75}, step=20)
    run.close()
    assert (tmp_path / "csv" / "scalars" / "eval" / "success.csv").read_text() == "10,0.5\n20,0.75\n"


def test_none_logs_no_scalars(tmp_path):
    run = RunLogger("none", tmp_path)
    run.log_scalars({"eval/success": 0.5}, step=10)
    run.flush()
    run.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures"]


def test_an_unknown_backend_is_refused_naming_it_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match=r"logger backend 'wandb' is not one of \['tensorboard', 'csv', 'none'\]"):
        RunLogger("wandb", tmp_path / "run")
    assert not (tmp_path / "run").exists()
