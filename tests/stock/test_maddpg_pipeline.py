"""A MADDPG made only of TorchRL parts, with the project's loss and sampler dropped in, on the flocking env.

The networks are built as in TorchRL's multi-agent MADDPG example (``MultiAgentMLP`` policy in a
``ProbabilisticActor`` with ``TanhDelta``, ``ValueOperator`` over a centralized ``MultiAgentMLP``); the data
comes from ``torchrl.collectors.Collector`` into a ``TensorDictReplayBuffer`` with
:class:`~flock_torchrl.replay.RankBasedSampler`; the targets follow ``SoftUpdate``. The same modules also train
with TorchRL's own ``DDPGLoss``.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import AdditiveGaussianModule, MultiAgentMLP, ProbabilisticActor, TanhDelta, ValueOperator
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.objectives import MADDPGLoss, MADDPGOptimizers
from flock_torchrl.replay import RankBasedSampler

NUM_ENVS, STEPS_PER_BATCH, CAPACITY, BATCH = 8, 20, 2_000, 64
FRAMES_PER_BATCH = NUM_ENVS * STEPS_PER_BATCH
OBS_KEY, ACT_KEY, VALUE_KEY = ("agents", "observation"), ("agents", "action"), ("agents", "state_action_value")


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    # small networks: intra-op threads only add contention on a shared machine
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def make_env() -> FlockingEnv:
    return FlockingEnv(num_envs=NUM_ENVS, scenario="static", seed=0)


def make_modules(env: FlockingEnv) -> tuple[ProbabilisticActor, TensorDictSequential, ValueOperator]:
    """The policy, the policy with exploration noise, and the critic, from TorchRL modules only."""
    torch.manual_seed(0)
    obs_dim = env.observation_spec[OBS_KEY].shape[-1]
    spec = env.full_action_spec_unbatched
    action_dim = spec[ACT_KEY].shape[-1]
    policy_net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=action_dim, n_agents=env.n_robots,
                               centralized=False, share_params=False, depth=2, num_cells=32, activation_class=nn.Tanh)
    policy = ProbabilisticActor(
        TensorDictModule(policy_net, in_keys=[OBS_KEY], out_keys=[("agents", "param")]),
        spec=spec, in_keys=[("agents", "param")], out_keys=[ACT_KEY], distribution_class=TanhDelta,
        distribution_kwargs={"low": spec[ACT_KEY].space.low, "high": spec[ACT_KEY].space.high}, return_log_prob=False,
    )
    explore = TensorDictSequential(
        policy, AdditiveGaussianModule(spec=spec, annealing_num_steps=10 * FRAMES_PER_BATCH, action_key=ACT_KEY)
    )
    q_net = MultiAgentMLP(n_agent_inputs=obs_dim + action_dim, n_agent_outputs=1, n_agents=env.n_robots,
                          centralized=True, share_params=False, depth=2, num_cells=32, activation_class=nn.Tanh)
    critic = ValueOperator(q_net, in_keys=[OBS_KEY, ACT_KEY], out_keys=[VALUE_KEY])
    return policy, explore, critic


def make_buffer() -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(CAPACITY), sampler=RankBasedSampler(CAPACITY),
                                  priority_key="td_error", batch_size=BATCH)


def make_collector(env: FlockingEnv, policy: TensorDictSequential, iterations: int) -> Collector:
    return Collector(env, policy, frames_per_batch=FRAMES_PER_BATCH, total_frames=iterations * FRAMES_PER_BATCH,
                     auto_register_policy_transforms=False)


def shared_sample_step(loss, optimizer, updater, buffer):
    """One update of the shared-sample loss on a prioritized batch: the batch (with its td_error) and the priorities
    its slots had before."""
    batch = buffer.sample()
    before = stored_priorities(buffer, batch["index"])
    out = loss(batch)  # writes batch["td_error"], [BATCH, n_robots]
    assert torch.isfinite(out["loss_value"]) and torch.isfinite(out["loss_actor"])
    optimizer.zero_grad()
    (out["loss_value"] + out["loss_actor"]).backward()
    optimizer.step()
    buffer.update_tensordict_priority(batch)
    updater.step()
    return batch, before


def stored_priorities(buffer: TensorDictReplayBuffer, index: torch.Tensor) -> torch.Tensor:
    """The sampler's current priority of each storage slot in ``index`` (read through its public state)."""
    state = buffer.sampler.state_dict()
    priority = torch.full((CAPACITY,), float("nan"), dtype=state["priority"].dtype)
    priority[state["slots"]] = state["priority"]
    return priority[index]


def snapshot(params: TensorDictBase) -> TensorDictBase:
    return params.data.clone()


def moved(before: TensorDictBase, after: TensorDictBase) -> bool:
    return all(not torch.equal(b, a) for b, a in zip(before.values(True, True), after.values(True, True), strict=True))


def with_agent_done_flags(batch: TensorDictBase) -> TensorDictBase:
    """Copies the root done / terminated flags next to the per-robot rewards, where ``DDPGLoss`` reads them."""
    reward_shape = batch.get(("next", "agents", "reward")).shape
    for flag in ("done", "terminated"):
        batch.set(("next", "agents", flag), batch.get(("next", flag)).unsqueeze(-1).expand(reward_shape))
    return batch


def test_maddpg_loss_trains_torchrl_modules_with_collector_rank_sampler_and_soft_update() -> None:
    env = make_env()
    policy, explore, critic = make_modules(env)
    loss = MADDPGLoss(policy, critic, gamma=0.95)
    updater = SoftUpdate(loss, tau=0.01)
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-3)
    buffer = make_buffer()
    online, target = snapshot(loss.actor_network_params), snapshot(loss.target_actor_network_params)
    critic_online = snapshot(loss.value_network_params)
    collector = make_collector(env, explore, iterations=3)
    for data in collector:
        buffer.extend(data.reshape(-1))
        explore[1].step(data.numel())
        for _ in range(4):
            batch, before = shared_sample_step(loss, optimizer, updater, buffer)
            after = stored_priorities(buffer, batch["index"])
            # the sampler keeps |δ| + eps, reduced over robots with its default "max"
            torch.testing.assert_close(after, batch["td_error"].amax(-1) + buffer.sampler.eps)
            assert not torch.equal(before, after)
    collector.shutdown()
    assert data.batch_size == (NUM_ENVS, STEPS_PER_BATCH)
    assert moved(online, loss.actor_network_params) and moved(critic_online, loss.value_network_params)
    assert moved(target, loss.target_actor_network_params)
    # the targets trail the online weights by exactly one Polyak step per update
    lagged = snapshot(loss.target_value_network_params)
    updater.step()
    expected = lagged.apply(lambda t, o: t + 0.01 * (o - t), loss.value_network_params.data)
    for key, value in expected.items(True, True):
        torch.testing.assert_close(loss.target_value_network_params.get(key), value)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(5, policy)
    assert torch.isfinite(rollout[ACT_KEY]).all()


def test_algorithm_1_per_robot_updates_with_torchrl_modules() -> None:
    env = make_env()
    policy, explore, critic = make_modules(env)
    loss = MADDPGLoss(policy, critic, gamma=0.95)
    optimizers = MADDPGOptimizers(loss, actor_lr=1e-3, critic_lr=1e-3, max_grad_norm=0.5)
    updater = SoftUpdate(loss, tau=0.01)
    buffer = make_buffer()
    collector = make_collector(env, explore, iterations=1)
    buffer.extend(next(iter(collector)).reshape(-1))
    collector.shutdown()
    for agent in range(loss.n_agents):
        batch = buffer.sample()  # a fresh prioritized sample per robot
        value_loss, abs_td_error = loss.value_loss(batch, agent=agent)
        buffer.update_priority(batch["index"], abs_td_error)
        torch.testing.assert_close(stored_priorities(buffer, batch["index"]), abs_td_error + buffer.sampler.eps)
        assert torch.isfinite(optimizers.step_critic(agent, value_loss))
        assert torch.isfinite(optimizers.step_actor(agent, loss.actor_loss(batch, agent=agent)))
    updater.step()


def test_torchrl_ddpg_loss_drops_in_on_the_same_modules() -> None:
    env = make_env()
    policy, explore, critic = make_modules(env)
    loss = DDPGLoss(actor_network=policy, value_network=critic, delay_value=True)
    loss.set_keys(state_action_value=VALUE_KEY, reward=("agents", "reward"), done=("agents", "done"),
                  terminated=("agents", "terminated"))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.95)
    updater = SoftUpdate(loss, tau=0.01)
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-3)
    buffer = make_buffer()
    online = snapshot(loss.actor_network_params)
    collector = make_collector(env, explore, iterations=2)
    for data in collector:
        buffer.extend(with_agent_done_flags(data.reshape(-1)))
        for _ in range(3):
            batch, before = shared_sample_step(loss, optimizer, updater, buffer)
            assert batch["td_error"].shape == (BATCH, env.n_robots)
            assert not torch.equal(before, stored_priorities(buffer, batch["index"]))
    collector.shutdown()
    assert moved(online, loss.actor_network_params)


def test_critic_loss_falls_on_a_fixed_batch() -> None:
    env = make_env()
    policy, explore, critic = make_modules(env)
    loss = MADDPGLoss(policy, critic, gamma=0.95)
    SoftUpdate(loss, tau=0.01)  # never stepped: the TD targets stay fixed, the critic fits them
    collector = make_collector(env, explore, iterations=2)
    buffer = make_buffer()
    for data in collector:
        buffer.extend(data.reshape(-1))
    collector.shutdown()
    batch = buffer.sample()
    next_action = loss.target_next_action(batch)
    optimizer = torch.optim.Adam(loss.value_network_params.values(True, True), lr=3e-3)

    def critic_loss() -> torch.Tensor:
        return sum(loss.value_loss(batch, agent, next_action=next_action)[0] for agent in range(loss.n_agents))

    first = critic_loss().item()
    for _ in range(200):
        optimizer.zero_grad()
        critic_loss().backward()
        optimizer.step()
    last = critic_loss().item()
    assert last < 0.05 * first, (first, last)
