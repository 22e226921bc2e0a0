"""Exported policies act as the torch policy: ONNX in a process that cannot import torch, and the .pt2 program."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.build import make_env
from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.deploy import deployed_actor, write_policy
from flock_torchrl.evaluation import load_policy, resolve_checkpoint
from tests.config.test_config_pretrained_commands import NAMES

pytestmark = pytest.mark.integration

EPISODES = 170  # x 60 steps: 10,200 flock observations per policy
TOLERANCE = 1e-5

# The ONNX side: numpy and onnxruntime only; `import torch` raises
NO_TORCH = """
import json, sys
sys.modules["torch"] = None
import numpy as np, onnxruntime as ort
try:
    import torch
    raise SystemExit("torch imported")
except ImportError:
    pass
options = ort.SessionOptions()
options.intra_op_num_threads = 1
out = {}
for name, onnx_path, obs_path, act_path in json.loads(sys.argv[1]):
    session = ort.InferenceSession(onnx_path, options, providers=["CPUExecutionProvider"])
    action = session.run(["action"], {"observation": np.load(obs_path)})[0]
    out[name] = [float(np.abs(action - np.load(act_path)).max()), list(action.shape)]
print(json.dumps(out))
"""


def fly(name: str, episodes: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Fresh episodes of the shipped policy ``name``: every observation it saw and the action it took."""
    payload = load_checkpoint(resolve_checkpoint(f"pretrained:{name}"))
    env = make_env(OmegaConf.create(payload["config"]["env"]), num_envs=episodes, seed=seed, device="cpu")
    policy = load_policy(payload, env)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.config.max_steps, policy, break_when_any_done=False)
    observation = rollout["agents", "observation"]
    return observation.reshape(-1, *observation.shape[-2:]), rollout["agents", "action"].reshape(
        -1, *observation.shape[-2:-1], 2)


def test_every_shipped_policy_exports_to_onnx_that_acts_as_torch_without_torch(tmp_path):
    jobs = []
    for name in NAMES:
        observation, action = fly(name, EPISODES, seed=9090)
        assert observation.shape[0] >= 10_000
        np.save(tmp_path / f"{name}_obs.npy", observation.numpy())
        np.save(tmp_path / f"{name}_act.npy", action.numpy())
        onnx_path = write_policy(deployed_actor(load_checkpoint(resolve_checkpoint(f"pretrained:{name}"))),
                                 tmp_path / f"{name}.onnx", "onnx")
        jobs.append([name, str(onnx_path), str(tmp_path / f"{name}_obs.npy"), str(tmp_path / f"{name}_act.npy")])
    done = subprocess.run([sys.executable, "-c", NO_TORCH, json.dumps(jobs)], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads(done.stdout.strip().splitlines()[-1])
    assert sorted(results) == sorted(NAMES)
    for name, (difference, shape) in results.items():
        assert difference <= TOLERANCE, (name, difference)
        assert shape[0] >= 10_000 and shape[-1] == 2


def test_one_robots_file_is_its_column_of_the_flocks(tmp_path):
    payload = load_checkpoint(resolve_checkpoint("pretrained:static_per_maddpg"))
    observation, action = fly("static_per_maddpg", 20, seed=9091)
    for robot in range(3):
        program = torch.export.load(write_policy(deployed_actor(payload, robot), tmp_path / f"r{robot}.pt2", "pt2"))
        torch.testing.assert_close(program.module()(observation[:, robot]), action[:, robot], rtol=0, atol=TOLERANCE)


def test_a_six_robot_set_policy_file_flies_ten(tmp_path):
    import onnxruntime as ort

    payload = load_checkpoint(resolve_checkpoint("pretrained:static_per_maddpg_n6"))
    actor = deployed_actor(payload)
    path = write_policy(actor, tmp_path / "n6.onnx", "onnx")
    cfg = OmegaConf.create(payload["config"]["env"])
    cfg.n_robots = 10
    observation = make_env(cfg, num_envs=16, seed=9092, device="cpu").reset()["agents", "observation"]
    assert observation.shape[1:] == (10, 6 + 4 * 9 + 5 * 5)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    onnx_action = session.run(["action"], {"observation": observation.numpy()})[0]
    with torch.no_grad():
        expected = actor(observation).numpy()
    assert onnx_action.shape == (16, 10, 2)
    assert np.abs(onnx_action - expected).max() <= TOLERANCE
