"""analysis.flock_sizes flies one set checkpoint at several flock sizes, with the controller on the same episodes."""
from __future__ import annotations

import json

import torch
from omegaconf import OmegaConf

from flock_torchrl.analysis import bar_report, flock_sizes
from flock_torchrl.evaluation import evaluate_baseline_for
from flock_torchrl.hydra_app import compose
from flock_torchrl.build import make_env, make_loss
from flock_torchrl.checkpoint import save_checkpoint


def set_checkpoint(path, n_robots: int = 6, scenario: str = "free"):
    """A checkpoint of freshly built (untrained) set networks for ``n_robots``, as flock-train would write it."""
    cfg = compose(["model=deepsets", f"env={scenario}", f"env.n_robots={n_robots}"])
    torch.manual_seed(0)
    loss = make_loss(cfg, make_env(cfg.env, num_envs=1, seed=0, device="cpu"))
    payload = {"config": OmegaConf.to_container(cfg, resolve=True), "loss": loss.state_dict(),
               "counters": {"episodes": 0}}
    return save_checkpoint(payload, path)


def test_one_row_per_size_with_the_controller_on_the_same_episodes(tmp_path):
    checkpoint = set_checkpoint(tmp_path / "six.pt")
    out, figure = tmp_path / "sizes.json", tmp_path / "sizes.png"
    assert flock_sizes.main(["--checkpoint", f"free={checkpoint}", "--robots", "3", "10", "--episodes", "3",
                             "--seed", "5", "--out", str(out), "--figure", str(figure)]) == 0
    result = json.loads(out.read_text())
    rows = result["results"]["free"]
    assert result["trained_robots"] == {"free": 6} and [row["n_robots"] for row in rows] == [3, 10]
    expected = evaluate_baseline_for(checkpoint, "olfati_saber", 3, 5, env_overrides={"n_robots": 10})
    assert rows[1]["olfati_saber"] == {key: expected[key] for key in flock_sizes.METRICS}
    assert figure.stat().st_size > 0 and "| free | 10 |" in result["markdown"]


def test_the_bar_report_holds_a_six_robot_policy_to_the_larger_flock_bar(tmp_path):
    checkpoint = set_checkpoint(tmp_path / "six.pt")
    out = tmp_path / "bar.json"
    assert bar_report.main(["--scenarios", "free", "--checkpoint", f"free={checkpoint}", "--episodes", "3",
                            "--out", str(out)]) == 0
    result = json.loads(out.read_text())["results"]
    assert list(result) == ["free"] and result["free"]["n_robots"] == 6 and result["free"]["min_success"] == 0.90
