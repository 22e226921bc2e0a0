"""A run directory that holds a run is never written over: a fresh single run is refused, a sweep launched again
continues its unfinished runs exactly and leaves its finished ones as they are."""
import hashlib
import signal
import time

import pytest

from flock_torchrl.hydra_app import _sweep_subdir
from flock_torchrl.train import existing_run
from flock_torchrl.checkpoint import load_checkpoint
from tests.helpers import REPO, assert_identical, run_cli, start_cli, tensorboard_scalars, without_config

SMOKE = ["experiment=smoke", "train.progress=false", "logger=tensorboard"]


def snapshot(directory):
    """Every file under ``directory`` (the lock file aside) with the SHA-256 of its bytes."""
    return {str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.rglob("*")) if p.is_file() and p.name != ".lock"}


def test_a_directory_holds_a_run_from_its_first_file():
    assert existing_run(REPO / "conf") is None


@pytest.mark.integration
def test_a_fresh_run_into_a_finished_run_or_one_killed_early_is_refused_and_changes_nothing(tmp_path):
    finished, early = tmp_path / "finished", tmp_path / "early"
    run_cli("flock_torchrl.train", *SMOKE, f"hydra.run.dir={finished}")
    early.mkdir()
    (early / ".hydra").mkdir()  # what a run killed before its first checkpoint leaves, besides train.log
    (early / ".hydra" / "config.yaml").write_text("seed: 0\n")
    for run_dir in (finished, early):
        before = snapshot(run_dir)
        proc = run_cli("flock_torchrl.train", *SMOKE, "seed=1", f"hydra.run.dir={run_dir}", check=False)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        assert lines[0].startswith(f"error: run directory {str(run_dir)!r} already holds a run")
        assert f"flock-train resume={run_dir}" in lines[0] and f"rm -r {run_dir}" in lines[0]
        assert snapshot(run_dir) == before


def test_sweep_directories_are_a_function_of_the_overrides():
    assert _sweep_subdir("maddpg", "free", 2) == "maddpg_free_seed2"
    other = "algorithm.actor_lr=0.003,train.episodes=20000"
    expected = "maddpg_free_seed2_" + hashlib.sha1(other.encode()).hexdigest()[:8]
    assert _sweep_subdir("maddpg", "free", 2, other) == expected
    assert _sweep_subdir("maddpg", "free", 2, "train.episodes=30000") != expected


SWEEP = ["-m", "experiment=smoke", "env=free", "env.num_envs=10", "train.episodes=60", "train.checkpoint_every=20",
         "train.eval_every=20", "train.figure_every=1000", "train.progress=false", "logger=tensorboard", "seed=0,1"]


def _runs(sweep_dir):
    return sorted(p for p in sweep_dir.iterdir() if p.is_dir())


@pytest.mark.integration
def test_a_sweep_killed_part_way_and_launched_again_ends_as_the_uninterrupted_sweep(tmp_path):
    reference, cut = tmp_path / "reference", tmp_path / "cut"
    run_cli("flock_torchrl.train", *SWEEP, f"hydra.sweep.dir={reference}")
    proc = start_cli("flock_torchrl.train", *SWEEP, f"hydra.sweep.dir={cut}")
    start = time.time()
    # seed 0 finished, seed 1 part-way: its first periodic checkpoint is on disk
    while proc.poll() is None and time.time() - start < 300:
        if any((run / "checkpoints" / "last.pt").exists() for run in cut.glob("*seed1*")):
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    first, second = _runs(cut)
    assert load_checkpoint(first / "checkpoints" / "last.pt")["counters"]["episodes"] == 60
    assert load_checkpoint(second / "checkpoints" / "last.pt")["counters"]["episodes"] < 60
    # what Hydra itself adds to a finished run's directory: its log lines, and the relaunch's config beside .hydra/
    untouched = lambda: {k: v for k, v in snapshot(first).items() if not k.startswith((".hydra_resume", "train.log"))}  # noqa: E731
    finished_before = untouched()

    proc = run_cli("flock_torchrl.train", *SWEEP, f"hydra.sweep.dir={cut}")
    assert f"{first}: finished (60 episodes), left as it is" in proc.stderr
    assert untouched() == finished_before
    assert [run.name for run in _runs(cut)] == [run.name for run in _runs(reference)]
    for done, expected in zip(_runs(cut), _runs(reference), strict=True):
        assert_identical(without_config(load_checkpoint(expected / "checkpoints" / "last.pt")),
                         without_config(load_checkpoint(done / "checkpoints" / "last.pt")))
        assert tensorboard_scalars(done) == tensorboard_scalars(expected)
