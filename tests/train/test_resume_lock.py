"""One writer per run directory: an flock on D/.lock, released when its process dies (SIGKILL too)."""
import os
import signal
import subprocess
import sys

import pytest

from flock_torchrl.train import RunDirInUseError, hold_run_dir, release_run_dir
from tests.helpers import REPO, run_cli

HOLDER = "import sys, time; from flock_torchrl.train import hold_run_dir; hold_run_dir(sys.argv[1]); " \
         "print('held', flush=True); time.sleep(600)"


@pytest.fixture
def holder(tmp_path):
    """Another process holding the lock of tmp_path / 'run'."""
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run_dir)], cwd=REPO, stdout=subprocess.PIPE,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, text=True)
    assert proc.stdout.readline().strip() == "held"
    yield run_dir, proc
    proc.kill()
    proc.wait()


def test_a_second_holder_is_refused_naming_the_pid_until_the_first_is_killed(holder):
    run_dir, proc = holder
    with pytest.raises(RunDirInUseError, match=rf"in use by process {proc.pid} "):
        hold_run_dir(run_dir)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (hold_run_dir(run_dir) / ".lock").read_text().strip() == str(os.getpid())
    release_run_dir(run_dir)


def test_holding_twice_in_one_process_is_a_no_op(tmp_path):
    assert hold_run_dir(tmp_path) == hold_run_dir(tmp_path)
    release_run_dir(tmp_path)


@pytest.mark.integration
def test_flock_train_into_a_held_directory_fails_at_once_without_writing(holder):
    run_dir, proc = holder
    for args in ([f"hydra.run.dir={run_dir}"], [f"resume={run_dir}"]):
        out = run_cli("flock_torchrl.train", "experiment=smoke", "train.progress=false", *args, check=False,
                      timeout=120)
        assert out.returncode == 2, out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and f"in use by process {proc.pid}" in lines[0] and str(run_dir) in lines[0], lines
    assert sorted(p.name for p in run_dir.iterdir()) == [".lock"]  # Hydra wrote neither .hydra nor a log
