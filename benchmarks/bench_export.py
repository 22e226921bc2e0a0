"""Latency of an exported policy: µs per robot per step, onnxruntime against torch eager and the ``.pt2`` program.

For each shipped policy given (default: the three-robot static PER-MADDPG policy and the six-robot set policy),
the whole-flock actor (``flock-export CHECKPOINT OUT.onnx`` / ``OUT.pt2``) is timed at batch 1 (one flock, what
one robot team runs on board each step) and batch 1024 (a simulator's batch of flocks), and robot 0's own file
(``--robot 0``) at batch 1 (what one robot carries). Runtimes, all on one thread: onnxruntime's CPU provider,
torch eager (the ``DeployedActor`` module under ``torch.inference_mode``), and the ``torch.export`` program
(``torch.export.load(...).module()``). Inputs are recorded observations of a fresh episode batch. Each cell: the
median over ``--repeats`` blocks of ``--calls`` calls (after a warm-up), in wall-clock µs per robot per call;
the ratio column is onnxruntime's over torch eager's, measured in the same run. File sizes beside.

Reference for on-board budgets: a swarm policy ran at 0.35 ms per step on a Crazyflie 2.1 (Huang et al., ICRA 2024).

Usage::

    python benchmarks/bench_export.py                       # writes benchmarks/results/export.json
    python benchmarks/bench_export.py --policies free_maddpg --calls 50 --repeats 3 --out /tmp/export.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from omegaconf import OmegaConf

from flock_torchrl.build import make_env
from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.deploy import deployed_actor, write_policy
from flock_torchrl.evaluation import resolve_checkpoint

RESULTS = Path(__file__).parent / "results" / "export.json"
ANCHOR_US = 350.0  # Huang et al., ICRA 2024: an on-board swarm policy's step on a Crazyflie 2.1


def median_us(call, calls: int, repeats: int) -> float:
    """Median over ``repeats`` blocks of the mean wall-clock µs of one ``call()`` in a block of ``calls``."""
    for _ in range(max(3, calls // 10)):
        call()
    blocks = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        blocks.append((time.perf_counter() - start) / calls * 1e6)
    return statistics.median(blocks)


def runtimes(actor, observation: torch.Tensor, folder: Path, tag: str) -> dict:
    """The three runtimes' callables on ``observation``, and the two files' sizes."""
    onnx_path = write_policy(actor, folder / f"{tag}.onnx", "onnx")
    pt2_path = write_policy(actor, folder / f"{tag}.pt2", "pt2")
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
    program = torch.export.load(str(pt2_path)).module()
    feed = {"observation": observation.numpy()}

    def eager():
        with torch.inference_mode():
            actor(observation)

    def exported():
        with torch.inference_mode():
            program(observation)

    return {"calls": {"onnxruntime": lambda: session.run(["action"], feed), "torch_eager": eager,
                      "torch_export_pt2": exported},
            "onnx_kib": onnx_path.stat().st_size / 1024, "pt2_kib": pt2_path.stat().st_size / 1024}


def measure(name: str, args: argparse.Namespace, folder: Path) -> list[dict]:
    payload = load_checkpoint(resolve_checkpoint(f"pretrained:{name}"))
    env = make_env(OmegaConf.create(payload["config"]["env"]), num_envs=max(args.batches), seed=args.seed,
                   device="cpu")
    observation = env.reset()["agents", "observation"]
    n = env.config.n_robots
    rows = []
    cases = [("flock", None, batch) for batch in args.batches] + [("robot 0", 0, 1)]
    for what, robot, batch in cases:
        actor = deployed_actor(payload, robot)
        x = observation[:batch] if robot is None else observation[:batch, robot]
        made = runtimes(actor, x.contiguous(), folder, f"{name}_{robot}_{batch}")
        robots = batch * (n if robot is None else 1)
        times = {rt: median_us(call, args.calls, args.repeats) / robots for rt, call in made["calls"].items()}
        rows.append({"policy": name, "file": what, "batch": batch, "robots_per_call": robots,
                     **{f"{rt}_us_per_robot": round(t, 3) for rt, t in times.items()},
                     "onnxruntime_vs_eager": round(times["onnxruntime"] / times["torch_eager"], 3),
                     "onnx_kib": round(made["onnx_kib"], 1), "pt2_kib": round(made["pt2_kib"], 1)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policies", nargs="+", default=["static_per_maddpg", "static_per_maddpg_n6"])
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 1024])
    parser.add_argument("--calls", type=int, default=2000, help="calls per timed block")
    parser.add_argument("--repeats", type=int, default=5, help="timed blocks per cell (the median is reported)")
    parser.add_argument("--seed", type=int, default=5050)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        rows = [row for name in args.policies for row in measure(name, args, Path(folder))]
    header = f"{'policy':24} {'file':8} {'batch':>5} {'ORT µs':>9} {'eager µs':>9} {'pt2 µs':>9} {'ORT/eager':>9} " \
             f"{'onnx KiB':>8} {'pt2 KiB':>8}"
    print(header)
    for r in rows:
        print(f"{r['policy']:24} {r['file']:8} {r['batch']:>5} {r['onnxruntime_us_per_robot']:>9.2f} "
              f"{r['torch_eager_us_per_robot']:>9.2f} {r['torch_export_pt2_us_per_robot']:>9.2f} "
              f"{r['onnxruntime_vs_eager']:>9.2f} {r['onnx_kib']:>8.0f} {r['pt2_kib']:>8.0f}")
    print(f"(µs per robot per call, 1 thread; on-board anchor: {ANCHOR_US:.0f} µs per step, Huang et al. 2024)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"benchmark": "export_latency", "torch": torch.__version__,
                                    "onnxruntime": ort.__version__, "threads": 1, "anchor_us_per_step": ANCHOR_US,
                                    "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
