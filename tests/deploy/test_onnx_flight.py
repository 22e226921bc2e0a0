"""An exported policy flies 200 episodes through the PettingZoo view as flock-eval's route flies the checkpoint."""
import dataclasses

import numpy as np
import onnxruntime as ort
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from flock_torchrl.checkpoint import load_checkpoint
from flock_torchrl.deploy import deployed_actor, write_policy
from flock_torchrl.envs import FlockingParallelEnv
from flock_torchrl.build import flocking_config
from flock_torchrl.evaluation import fly_checkpoint, resolve_checkpoint
from flock_torchrl.metrics.episode import episode_metrics

pytestmark = pytest.mark.integration

EPISODES, SEED = 200, 6161  # flock-eval's episode k with eval.num_envs=1 is a fresh env seeded SEED + k


def fly_onnx(session: ort.InferenceSession, env: FlockingParallelEnv, seed: int) -> TensorDict:
    """One episode of the ONNX policy through the PettingZoo API: what episode_metrics reads, ``[T]``."""
    observations, _ = env.reset(seed=seed)
    states, rewards = [], []
    while env.agents:
        agents = list(env.agents)
        flock = np.stack([observations[a] for a in agents])[None].astype(np.float32)
        action = session.run(["action"], {"observation": flock})[0][0]
        observations, reward, _, _, _ = env.step({a: action[i] for i, a in enumerate(agents)})
        states.append({key: value.clone() for key, value in env.state_tensors.items()})
        rewards.append(torch.tensor([reward[a] for a in agents], dtype=torch.float64).unsqueeze(-1))
    state = {key: torch.stack([s[key] for s in states]) for key in states[0]}
    return TensorDict({"next": {"state": state, "agents": {"reward": torch.stack(rewards)}}}, batch_size=[len(states)])


def test_the_onnx_policy_flies_the_episodes_of_flock_eval_with_the_same_metrics(tmp_path):
    payload = load_checkpoint(resolve_checkpoint("pretrained:static_per_maddpg"))
    env_cfg = OmegaConf.create(payload["config"]["env"])
    expected, _, _ = fly_checkpoint(payload, env_cfg, OmegaConf.create({"episodes": EPISODES, "num_envs": 1,
                                                                         "seed": SEED}))
    session = ort.InferenceSession(str(write_policy(deployed_actor(payload), tmp_path / "flock.onnx", "onnx")),
                                   providers=["CPUExecutionProvider"])
    config = flocking_config(env_cfg)
    env = FlockingParallelEnv(**{f.name: getattr(config, f.name) for f in dataclasses.fields(config)})
    per_episode = [episode_metrics(fly_onnx(session, env, SEED + k), config) for k in range(EPISODES)]
    flown = {key: float(np.mean([m[key] for m in per_episode])) for key in ("success", "ccbrr", "ccbro",
                                                                            "episode_return")}
    assert flown["success"] == pytest.approx(expected["success"], abs=1e-6) and 0 < expected["success"] <= 1
    assert flown["ccbrr"] == pytest.approx(expected["ccbrr"], abs=1e-6)  # counts per episode: equal
    assert flown["ccbro"] == pytest.approx(expected["ccbro"], abs=1e-6)
    # the ONNX actions differ from torch's by ~1e-7 and the dynamics carry that for 60 steps: the mean return (~32.5)
    # differed by 1.4e-4 (4.4e-6 relative) on these episodes
    assert flown["episode_return"] == pytest.approx(expected["episode_return"], rel=1e-5)
