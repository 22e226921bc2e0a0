"""The real command lines in subprocesses: smoke runs, TensorBoard tags, clear errors, eval and export."""
import json

import pytest
import torch

from tests.helpers import run_cli

pytestmark = pytest.mark.integration

SMOKE = ["experiment=smoke", "train.progress=false"]


# The algorithm group only picks the replay default (rank for per_maddpg, uniform for maddpg), so the code paths
# are the three replays.
@pytest.mark.parametrize("algorithm, replay", [("per_maddpg", "rank"), ("per_maddpg", "proportional"),
                                               ("maddpg", "uniform")])
def test_smoke_run_of_every_algorithm_and_replay(tmp_path, algorithm, replay):
    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", *SMOKE, f"algorithm={algorithm}", f"replay={replay}", "env=free",
            "logger=csv", f"hydra.run.dir={run_dir}")
    payload = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    assert payload["counters"]["episodes"] == 80
    assert payload["counters"]["update_rounds"] > 0
    assert payload["config"]["algorithm"]["name"] == algorithm and payload["config"]["replay"]["name"] == replay
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert list((run_dir / "figures").glob("*.png"))


def test_best_checkpoint_holds_the_policy_of_the_best_evaluation(tmp_path):
    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", *SMOKE, "env=free", "logger=csv", "train.eval_every=20", "train.best_by=return",
            f"hydra.run.dir={run_dir}")
    rows = (run_dir / "csv" / "scalars" / "eval" / "episode_return.csv").read_text().split()
    returns = {int(float(step)): float(value) for step, value in (row.split(",")[:2] for row in rows)}
    best_episode = max(returns, key=returns.get)
    best = torch.load(run_dir / "checkpoints" / "best.pt", weights_only=True)
    assert best["replay"] is None
    assert best["counters"]["episodes"] == best_episode
    assert best["counters"]["best_eval_return"] == pytest.approx(returns[best_episode])
    last = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    assert last["counters"]["best_eval_return"] == pytest.approx(max(returns.values()))


def _csv_series(run_dir, name):
    rows = (run_dir / "csv" / "scalars" / "eval" / f"{name}.csv").read_text().split()
    return {int(float(step)): float(value) for step, value in (row.split(",")[:2] for row in rows)}


def test_best_checkpoint_meets_the_most_quality_bar_criteria(tmp_path):
    from omegaconf import OmegaConf

    from flock_torchrl.envs import FlockingEnv
    from flock_torchrl.metrics import episode_metrics
    from flock_torchrl.policies import OlfatiSaberController
    from flock_torchrl.build import flocking_config

    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", *SMOKE, "env=static", "logger=csv", "train.eval_every=20", f"hydra.run.dir={run_dir}")
    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    env = FlockingEnv(num_envs=cfg.train.eval_episodes, seed=cfg.train.eval_seed, config=flocking_config(cfg.env))
    with torch.no_grad():
        reference = episode_metrics(env.rollout(cfg.env.max_steps, OlfatiSaberController(env.config)), env.config)
    series = {name: _csv_series(run_dir, name) for name in ("success", "ccbrr", "ccbro", "connectivity")}
    # the static bar: success >= 0.9, CCBRR <= 0.5, CCBRO <= the controller's on the same episodes, connectivity >= 0.95
    met = {step: int(series["success"][step] >= 0.9) + int(series["ccbrr"][step] <= 0.5)
           + int(series["ccbro"][step] <= reference["ccbro"]) + int(series["connectivity"][step] >= 0.95)
           for step in series["success"]}
    assert _csv_series(run_dir, "bar_criteria_met") == {step: float(count) for step, count in met.items()}
    best = torch.load(run_dir / "checkpoints" / "best.pt", weights_only=True)
    assert met[best["counters"]["episodes"]] == max(met.values())
    assert best["counters"]["best_eval_score"][0] == max(met.values())


def test_tensorboard_tags_are_written(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", *SMOKE, "logger=tensorboard", f"hydra.run.dir={run_dir}")
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0, "images": 0})
    events.Reload()
    tags = set(events.Tags()["scalars"])
    expected = {"train/episode_return", "train/episode_reward_goal", "train/episode_reward_separation",
                "train/episode_reward_cohesion", "train/episode_reward_obstacle", "train/episode_reward_smooth",
                "train/episode_reward_consensus", "train/episode_reward_wall", "train/episode_reward_speed",
                "train/loss_critic/robot_0", "train/loss_actor/robot_2", "train/td_error_mean/robot_1",
                "train/beta", "train/exploration_sigma", "perf/transitions_per_s", "eval/success", "eval/ccbrr",
                "eval/ccbro", "eval/mdbrt", "eval/mdbrr", "eval/connectivity"}
    assert expected <= tags, expected - tags
    assert "eval/trajectory" in events.Tags()["images"]


def test_corrupt_and_foreign_checkpoints_give_clear_errors(tmp_path):
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.pt").write_bytes(b"\x00not a checkpoint")
    proc = run_cli("flock_torchrl.train", f"resume={run_dir}", check=False)
    assert proc.returncode == 2 and "corrupt" in proc.stderr and "Traceback" not in proc.stderr
    torch.save({"state_dict": {}}, run_dir / "checkpoints" / "last.pt")
    proc = run_cli("flock_torchrl.evaluate", f"checkpoint={run_dir / 'checkpoints' / 'last.pt'}", check=False)
    assert proc.returncode == 2 and "not a flock_torchrl checkpoint" in proc.stderr


def test_a_bad_value_is_one_line_from_the_command(tmp_path):
    # typos and wrong types fail at compose time: tests/config/test_config.py composes them in process
    proc = run_cli("flock_torchrl.train", "policy=greedy", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode == 2 and "policy='greedy'" in proc.stderr


def test_eval_prints_json_metrics_for_checkpoint_and_baselines(tmp_path):
    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", *SMOKE, "logger=none", f"hydra.run.dir={run_dir}")
    proc = run_cli("flock_torchrl.evaluate", f"checkpoint={run_dir}/checkpoints/last.pt", "eval.episodes=12",
                   "eval.num_envs=5", "eval.seed=1", f"hydra.run.dir={tmp_path / 'eval'}")
    metrics = json.loads(proc.stdout.strip().splitlines()[-1])
    assert metrics["episodes"] == 12 and metrics["scenario"] == "static"
    assert {"ccbrr", "ccbro", "mdbrt", "mdbrr", "success", "connectivity", "episode_return"} <= set(metrics)
    assert (tmp_path / "eval" / "trajectory.png").is_file() and (tmp_path / "eval" / "episode.gif").is_file()
    proc = run_cli("flock_torchrl.evaluate", "policy=olfati_saber", "env=free", "eval.episodes=32",
                   "eval.gif=false", f"hydra.run.dir={tmp_path / 'os'}")
    assert json.loads(proc.stdout.strip().splitlines()[-1])["success"] >= 0.9


def test_shipped_policy_loads_and_flies(tmp_path):
    proc = run_cli("flock_torchrl.evaluate", "checkpoint=pretrained:free_per_maddpg", "eval.episodes=50",
                   "eval.seed=77", "eval.gif=false", f"hydra.run.dir={tmp_path}")
    metrics = json.loads(proc.stdout.strip().splitlines()[-1])
    assert metrics["scenario"] == "free" and metrics["success"] >= 0.9
    assert metrics["policy"] == "maddpg" and metrics["algorithm"] == "per_maddpg"
    proc = run_cli("flock_torchrl.evaluate", "checkpoint=pretrained:nowhere_maddpg", check=False)
    assert proc.returncode == 2 and "free_per_maddpg" in proc.stderr


def test_export_ships_the_candidate_with_the_best_validation_return(tmp_path):
    run_dir = tmp_path / "run"
    run_cli("flock_torchrl.train", *SMOKE, "env=free", "logger=none", "train.eval_every=20", f"hydra.run.dir={run_dir}")
    candidates = [run_dir / "checkpoints" / name for name in ("episode_0000040.pt", "last.pt")]
    shipped = tmp_path / "free_per_maddpg.pt"
    proc = run_cli("flock_torchrl.export", *map(str, candidates), str(shipped), "--episodes", "8")
    rows = [line.split() for line in proc.stdout.splitlines() if line.startswith(("*", " "))]
    scores = {row[-1]: (float(row[-2]), row[0] == "*") for row in rows}
    assert len(scores) == 2 and sum(chosen for _, chosen in scores.values()) == 1
    best = max(scores, key=lambda path: scores[path][0])
    assert scores[best][1] and f"from {best}" in proc.stdout
    payload = torch.load(shipped, weights_only=True)
    assert payload["replay"] is None and payload["optimizers"] is None
    assert shipped.with_suffix(".yaml").read_text().startswith("# training config of free_per_maddpg.pt")
    out = run_cli("flock_torchrl.evaluate", f"checkpoint={shipped}", "eval.episodes=8", "eval.num_envs=8",
                  "eval.gif=false", f"eval.output_dir={tmp_path / 'eval'}")
    assert json.loads(out.stdout.strip().splitlines()[-1])["episodes"] == 8
    # a run directory offers only its best.pt, or with --every-checkpoint all that it kept
    proc = run_cli("flock_torchrl.export", str(run_dir), str(run_dir), "--every-checkpoint", str(shipped),
                   "--episodes", "8")
    offered = {line.split()[-1] for line in proc.stdout.splitlines() if line.startswith(("*", " "))}
    assert offered == {str(p) for p in (run_dir / "checkpoints").glob("*.pt")} and len(offered) >= 3
    proc = run_cli("flock_torchrl.export", str(run_dir), str(shipped))
    assert f"from {run_dir / 'checkpoints' / 'best.pt'}" in proc.stdout
    # --select bar: most quality-bar criteria met on the validation episodes first, then the smallest shortfall,
    # then the largest margin, then the return
    proc = run_cli("flock_torchrl.export", str(run_dir), "--every-checkpoint", "--select", "bar",
                   str(shipped), "--episodes", "8")
    rows = [line.split() for line in proc.stdout.splitlines() if line.startswith(("*", " "))]
    scores = {row[-1]: (int(row[-5].split("/")[0]), -float(row[-4]), float(row[-3]), float(row[-2])) for row in rows}
    chosen = [row[-1] for row in rows if row[0] == "*"]
    assert len(chosen) == 1 and scores[chosen[0]] == max(scores.values()) and f"from {chosen[0]}" in proc.stdout
