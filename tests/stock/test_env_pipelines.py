"""The env parts inside stock TorchRL pipelines: batched and transformed envs, pixel rendering and video
recording, the PettingZoo view under TorchRL's wrapper, and the multi-agent dialect used the way TorchRL's
multi-agent example scripts use it (VmasEnv's n_agents, group_map and render)."""
import functools

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import Compose, ParallelEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import ExplorationType, MarlGroupMapType, check_env_specs, set_exploration_type
from torchrl.modules import ProbabilisticActor, TanhDelta
from torchrl.modules.models.multiagent import MultiAgentMLP
from torchrl.record import PixelRenderTransform, VideoRecorder
from torchrl.record.loggers import CSVLogger

from flock_torchrl.envs import REWARD_TERM_KEYS, FlockingEnv, FlockingParallelEnv

SCENARIOS = ["free", "static", "dynamic"]
MAX_STEPS = 60  # the env's default episode length


def with_episode_stats(env):
    return TransformedEnv(
        env,
        Compose(
            RewardSum(in_keys=[("agents", "reward")], out_keys=[("agents", "episode_reward")]),
            StepCounter(),
        ),
    )


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("num_envs", [1, 8])
def test_reward_sum_and_step_counter(scenario, num_envs):
    env = with_episode_stats(FlockingEnv(num_envs=num_envs, scenario=scenario, seed=0))
    check_env_specs(env)
    td = env.rollout(MAX_STEPS)
    reward = td["next", "agents", "reward"]
    torch.testing.assert_close(td["next", "agents", "episode_reward"], reward.cumsum(dim=1))
    steps = torch.arange(1, MAX_STEPS + 1).expand(num_envs, MAX_STEPS)
    assert torch.equal(td["next", "step_count"].squeeze(-1), steps)


@pytest.mark.integration
def test_parallel_env_of_batched_flocking_envs():
    make_env = functools.partial(FlockingEnv, num_envs=2, scenario="dynamic")
    env = ParallelEnv(2, make_env)
    try:
        env.set_seed(3)
        check_env_specs(env)
        td = env.rollout(MAX_STEPS)
        assert td.batch_size == (2, 2, MAX_STEPS)
        assert td["next", "agents", "observation"].shape == (2, 2, MAX_STEPS, 3, 39)
        assert bool(td["next", "truncated"][..., -1, :].all())
        first = td["state", "target_pos"][:, :, 0]
        assert not torch.equal(first[0], first[1])  # the workers are seeded apart
    finally:
        env.close()


@pytest.mark.parametrize("num_envs", [1, 4])
def test_pixel_render_transform_and_video_recorder(tmp_path, num_envs):
    logger = CSVLogger("run", log_dir=str(tmp_path), video_format="pt")
    env = FlockingEnv(num_envs=num_envs, scenario="static", seed=0)
    env = env.append_transform(PixelRenderTransform(mode="rgb_array", width=64, height=48))
    env = env.append_transform(VideoRecorder(logger=logger, tag="flock"))
    check_env_specs(env)
    td = env.rollout(10)
    frames = np.asarray(td["next", "pixels"].tolist())
    assert frames.shape == (num_envs, 10, 48, 64, 3) and frames.dtype == np.uint8
    env.transform[-1].dump()
    (video_file,) = (tmp_path / "run" / "videos").iterdir()
    video = torch.load(video_file)
    assert video.dtype == torch.uint8 and video.shape[-3:] == (3, 48, 64)


def test_pettingzoo_view_under_torchrl_wrapper():
    env = PettingZooWrapper(
        env=FlockingParallelEnv(scenario="dynamic", seed=0),
        group_map=MarlGroupMapType.ALL_IN_ONE_GROUP,
        return_state=True,
    )
    check_env_specs(env)
    td = with_episode_stats(env).rollout(MAX_STEPS)
    for key in REWARD_TERM_KEYS:
        assert td["next", "agents", "info", key].shape == (MAX_STEPS, 3)
    assert bool((td["next", "agents", "info", "reward_goal"] != 0).all())
    torch.testing.assert_close(td["next", "agents", "episode_reward"], td["next", "agents", "reward"].cumsum(0))


def _rendering_callback(env, td):
    env.frames.append(env.render(mode="rgb_array", agent_index_focus=None))


def test_multi_agent_dialect_as_stock_scripts_use_it():
    env = FlockingEnv(num_envs=3, scenario="static", seed=0, max_steps=20)
    action_spec = env.full_action_spec_unbatched
    actor_net = MultiAgentMLP(
        n_agent_inputs=env.observation_spec["agents", "observation"].shape[-1],
        n_agent_outputs=action_spec[env.action_key].shape[-1],
        n_agents=env.n_agents,
        centralised=False,
        share_params=False,
        depth=1,
        num_cells=16,
    )
    policy = ProbabilisticActor(
        module=TensorDictModule(actor_net, in_keys=[("agents", "observation")], out_keys=[("agents", "param")]),
        spec=action_spec,
        in_keys=[("agents", "param")],
        out_keys=[env.action_key],
        distribution_class=TanhDelta,
        distribution_kwargs={"low": action_spec[env.action_key].space.low,
                             "high": action_spec[env.action_key].space.high},
        return_log_prob=False,
    )
    assert list(env.group_map) == ["agents"] and len(env.group_map["agents"]) == env.n_agents
    env.frames = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(20, policy=policy, callback=_rendering_callback, break_when_any_done=False)
    assert rollout["agents", "action"].abs().max() <= env.config.max_force
    assert len(env.frames) == 19  # rollout calls back after every step but the last
    assert not np.array_equal(env.frames[0], env.frames[-1])  # the robots moved
    video = torch.tensor(np.transpose(env.frames, (0, 3, 1, 2)), dtype=torch.uint8).unsqueeze(0)
    assert video.shape == (1, 19, 3, 320, 320)
