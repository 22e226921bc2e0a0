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


class TorchAtBatchTwo:
    """The torch policy behind onnxruntime's ``run`` signature, its observation computed in a batch of two (the
    same row twice): the same function as flock-eval's batch of one, reached through another matrix kernel."""

    def __init__(self, actor: torch.nn.Module) -> None:
        self.actor = actor

    def run(self, names: list[str], feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        with torch.no_grad():
            return [self.actor(torch.from_numpy(feeds["observation"]).repeat(2, 1, 1))[:1].numpy()]


def fly_onnx(session: ort.InferenceSession | TorchAtBatchTwo, env: FlockingParallelEnv, seed: int) -> TensorDict:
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
    actor = deployed_actor(payload)
    session = ort.InferenceSession(str(write_policy(actor, tmp_path / "flock.onnx", "onnx")),
                                   providers=["CPUExecutionProvider"])
    config = flocking_config(env_cfg)
    env = FlockingParallelEnv(**{f.name: getattr(config, f.name) for f in dataclasses.fields(config)})

    def flown(policy: ort.InferenceSession | TorchAtBatchTwo) -> dict[str, float]:
        per_episode = [episode_metrics(fly_onnx(policy, env, SEED + k), config) for k in range(EPISODES)]
        return {key: float(np.mean([m[key] for m in per_episode])) for key in ("success", "ccbrr", "ccbro",
                                                                               "episode_return")}

    onnx_flown, torch_flown = flown(session), flown(TorchAtBatchTwo(actor))
    assert onnx_flown["success"] == pytest.approx(expected["success"], abs=1e-6) and 0 < expected["success"] <= 1
    assert onnx_flown["ccbrr"] == pytest.approx(expected["ccbrr"], abs=1e-6)  # counts per episode: equal
    assert onnx_flown["ccbro"] == pytest.approx(expected["ccbro"], abs=1e-6)
    # Returns: float32 actions that differ in the last bit (onnxruntime's kernels, or torch's own at another batch
    # size) are carried by 60 steps of contact dynamics into mean returns (~32.5) 1e-4 to 5e-4 apart. The floor is
    # torch's own: the same policy at batch two instead of one. The ONNX file stays within it.
    torch_floor = abs(torch_flown["episode_return"] - expected["episode_return"])
    assert torch_floor > 0  # the two kernels did differ on these episodes, so the floor is a measurement
    assert abs(onnx_flown["episode_return"] - expected["episode_return"]) <= torch_floor
