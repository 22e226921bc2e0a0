"""A real run killed with SIGKILL at a seeded moment and resumed ends bit-identical to the uninterrupted run."""
import random
import signal
import time

import pytest

from flock_torchrl.checkpoint import load_checkpoint
from tests.helpers import assert_identical, run_cli, start_cli, tensorboard_scalars, without_config

pytestmark = pytest.mark.integration

# Checkpoints every 20-episode batch, so that the kill falls between, or during, checkpoints.
RUN = ["experiment=smoke", "env=free", "train.episodes=160", "train.checkpoint_every=20", "train.eval_every=40",
       "train.figure_every=1000", "train.progress=false", "logger=tensorboard"]




def _killed_run(run_dir, seed, model=()):
    proc = start_cli("flock_torchrl.train", *RUN, *model, f"hydra.run.dir={run_dir}")
    last = run_dir / "checkpoints" / "last.pt"
    try:
        start = time.time()
        while not last.exists() and proc.poll() is None and time.time() - start < 300:
            time.sleep(0.05)
        time.sleep(random.Random(seed).uniform(0.0, 2.0))
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    return load_checkpoint(last)["counters"]["episodes"]


@pytest.mark.parametrize("seed, model", [(0, ()), (1, ("model=local", "env.n_robots=5"))], ids=["mlp", "local"])
def test_sigkill_then_resume_is_bit_identical_to_the_uninterrupted_run(tmp_path, seed, model):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    run_cli("flock_torchrl.train", *RUN, *model, f"hydra.run.dir={ref}")
    killed_at = _killed_run(cut, seed, model)
    assert 0 < killed_at < 160, killed_at
    run_cli("flock_torchrl.train", f"resume={cut}", "train.progress=false")

    expected, actual = load_checkpoint(ref / "checkpoints" / "last.pt"), load_checkpoint(cut / "checkpoints" / "last.pt")
    assert expected["counters"]["episodes"] == 160 and expected["replay"]["size"] > 0
    assert_identical(without_config(expected), without_config(actual))
    scalars = tensorboard_scalars(ref)
    assert "train/episode_return" in scalars and "eval/episode_return" in scalars
    assert [step for step, _ in scalars["train/episode_return"]] == list(range(20, 161, 20))
    assert tensorboard_scalars(cut) == scalars
