"""The set networks against a brute-force observation builder: invariance, masking, any N, and MADDPG's losses."""
from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.envs.perception import perceived_obstacles
from flock_torchrl.modules.set_networks import (
    DeepSetsActor,
    PooledCritic,
    make_set_actor,
    make_set_critic,
    masked_pool,
    other_robot_index,
    split_observation,
)
from flock_torchrl.objectives import MADDPGLoss, MADDPGOptimizers

RHO_C, RHO_P, ACT, K = 0.2, 0.3, 2, 5
OBS_KEY, ACT_KEY = ("agents", "observation"), ("agents", "action")
CLOSE = {"atol": 1e-5, "rtol": 1e-5}
WIDTHS = {"encoder_cells": 16, "head_cells": 16}


def flock(n: int, m: int, seed: int = 0, spread: float = 0.3) -> dict[str, torch.Tensor]:
    """A random batch of K arenas: robots close enough that some are in range and some obstacles seen."""
    g = torch.Generator().manual_seed(seed)
    return {
        "pos": spread * torch.rand(K, n, 2, generator=g),
        "vel": torch.randn(K, n, 2, generator=g) * 0.1,
        "target": torch.rand(K, 2, generator=g),
        "obstacle_pos": 3 * spread * torch.rand(K, m, 2, generator=g),  # some seen, some not
        "obstacle_vel": torch.randn(K, m, 2, generator=g) * 0.1,
    }


def flat_observation(state: dict[str, torch.Tensor]) -> torch.Tensor:
    """The documented layout, robot by robot: own (6), others' positions then velocities (j increasing, x then y),
    then per obstacle (relative position, relative velocity, seen flag), unseen obstacles all zeros."""
    pos, vel = state["pos"], state["vel"]
    k, n, _ = pos.shape
    seen = perceived_obstacles(pos, state["obstacle_pos"], RHO_C, RHO_P)
    rows = []
    for i in range(n):
        others = [j for j in range(n) if j != i]
        own = [pos[:, i], vel[:, i], state["target"] - pos[:, i]]
        rel_pos = [pos[:, j] - pos[:, i] for j in others]
        rel_vel = [vel[:, j] - vel[:, i] for j in others]
        obstacles = []
        for o in range(state["obstacle_pos"].shape[1]):
            flag = seen[:, i, o].float().unsqueeze(-1)
            obstacles += [(state["obstacle_pos"][:, o] - pos[:, i]) * flag,
                          (state["obstacle_vel"][:, o] - vel[:, i]) * flag, flag]
        rows.append(torch.cat(own + rel_pos + rel_vel + obstacles, dim=-1))
    return torch.stack(rows, dim=1)


def permuted(state: dict[str, torch.Tensor], robots: torch.Tensor | None = None,
             obstacles: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    out = dict(state)
    if robots is not None:
        out["pos"], out["vel"] = state["pos"][:, robots], state["vel"][:, robots]
    if obstacles is not None:
        out["obstacle_pos"] = state["obstacle_pos"][:, obstacles]
        out["obstacle_vel"] = state["obstacle_vel"][:, obstacles]
    return out


@pytest.fixture
def actor() -> DeepSetsActor:
    torch.manual_seed(0)
    return DeepSetsActor(-2 * torch.ones(ACT), 2 * torch.ones(ACT), rho_c=RHO_C, **WIDTHS)


@pytest.fixture
def critic() -> PooledCritic:
    torch.manual_seed(1)
    return PooledCritic(ACT, rho_c=RHO_C, **WIDTHS)


# ----------------------------------------------------------------------------- reading the observation
def test_the_reference_builder_is_the_env_observation() -> None:
    env = FlockingEnv(num_envs=3, seed=0, config=FlockingConfig(scenario="static", n_robots=4, obstacle_order="index"))
    td = env.reset()
    for _ in range(15):
        td["agents", "action"] = torch.rand(3, 4, 2) * 4 - 2
        td = env.step(td)["next"]
    s = td["state"]
    state = {"pos": s["robot_pos"], "vel": s["robot_vel"], "target": s["target_pos"],
             "obstacle_pos": s["obstacle_pos"], "obstacle_vel": s["obstacle_vel"]}
    cfg = env.config
    assert (cfg.rho_c, cfg.rho_p) == (RHO_C, RHO_P)
    torch.testing.assert_close(flat_observation(state), td["agents", "observation"], **CLOSE)


def test_split_observation_returns_each_robots_view_of_the_others() -> None:
    state = flock(4, 3)
    sets = split_observation(flat_observation(state), RHO_C)
    pos, vel = state["pos"], state["vel"]
    for i in range(4):
        for slot, j in enumerate(other_robot_index(4)[i].tolist()):
            torch.testing.assert_close(sets.neighbours[:, i, slot], torch.cat([pos[:, j] - pos[:, i],
                                                                              vel[:, j] - vel[:, i]], -1))
            assert torch.equal(sets.neighbour_mask[:, i, slot], (pos[:, j] - pos[:, i]).norm(dim=-1) <= RHO_C)
    seen = perceived_obstacles(pos, state["obstacle_pos"], RHO_C, RHO_P)
    assert torch.equal(sets.obstacle_mask, seen) and seen.any() and not seen.all()
    torch.testing.assert_close(sets.own[..., 4:], state["target"].unsqueeze(1) - pos)


def test_other_robot_index_skips_each_robot_itself() -> None:
    for n in (1, 2, 5):
        assert other_robot_index(n).tolist() == [[j for j in range(n) if j != i] for i in range(n)]


def test_masked_pool_matches_a_loop() -> None:
    g = torch.Generator().manual_seed(3)
    x, mask = torch.randn(6, 4, 3, generator=g), torch.rand(6, 4, generator=g) > 0.5
    mask[0] = False
    out = masked_pool(x, mask, "mean_max")
    for b in range(6):
        kept = x[b][mask[b]]
        expected = torch.cat([kept.mean(0), kept.amax(0)]) if len(kept) else torch.zeros(6)
        torch.testing.assert_close(out[b], expected)
    assert masked_pool(torch.zeros(2, 0, 3), torch.zeros(2, 0, dtype=torch.bool), "max").shape == (2, 3)


# ----------------------------------------------------------------------------- invariance and masking
def test_permuting_robots_permutes_actions_and_permuting_obstacles_changes_nothing(actor: DeepSetsActor) -> None:
    state = flock(5, 4)
    action, param = actor(flat_observation(state))
    robots, obstacles = torch.tensor([3, 0, 4, 2, 1]), torch.tensor([2, 3, 1, 0])
    moved, _ = actor(flat_observation(permuted(state, robots=robots)))
    torch.testing.assert_close(moved, action[:, robots], **CLOSE)
    reordered, _ = actor(flat_observation(permuted(state, obstacles=obstacles)))
    torch.testing.assert_close(reordered, action, **CLOSE)
    assert split_observation(flat_observation(state), RHO_C).neighbour_mask.any()
    assert (action.abs() <= 2).all() and torch.allclose(action, 2 * torch.tanh(param))


def test_permuting_robots_permutes_values_and_permuting_obstacles_changes_nothing(critic: PooledCritic) -> None:
    state = flock(5, 4)
    act = torch.rand(K, 5, ACT, generator=torch.Generator().manual_seed(4)) * 4 - 2
    q = critic(flat_observation(state), act)
    robots, obstacles = torch.tensor([1, 4, 0, 3, 2]), torch.tensor([3, 1, 0, 2])
    torch.testing.assert_close(critic(flat_observation(permuted(state, robots=robots)), act[:, robots]),
                               q[:, robots], **CLOSE)
    torch.testing.assert_close(critic(flat_observation(permuted(state, obstacles=obstacles)), act), q, **CLOSE)


def test_the_critic_reads_every_other_robots_action(critic: PooledCritic) -> None:
    state = flock(4, 2)
    act = torch.zeros(K, 4, ACT)
    q = critic(flat_observation(state), act)
    act[:, 3] = 1.0
    changed = critic(flat_observation(state), act)
    assert ((changed - q).abs()[:, :3] > 0).all()


def test_out_of_range_neighbours_and_unseen_obstacles_change_no_action(actor: DeepSetsActor) -> None:
    state = flock(4, 3)
    observation = flat_observation(state)
    sets = split_observation(observation, RHO_C)
    assert (~sets.neighbour_mask).any() and (~sets.obstacle_mask).any()
    action, _ = actor(observation)
    noisy = observation.clone()
    g = torch.Generator().manual_seed(5)
    others, m = 3, 3
    pos = noisy[..., 6:6 + 2 * others].reshape(K, 4, others, 2)
    vel = noisy[..., 6 + 2 * others:6 + 4 * others].reshape(K, 4, others, 2)
    far = ~sets.neighbour_mask
    # still out of range: pushed further out along a random direction, with a new velocity
    pos[far] = pos[far] * (1 + torch.rand(int(far.sum()), 1, generator=g)) + 0.5 * pos[far].sign()
    vel[far] = torch.randn(int(far.sum()), 2, generator=g)
    obstacles = noisy[..., 6 + 4 * others:].reshape(K, 4, m, 5)
    unseen = ~sets.obstacle_mask
    obstacles[unseen] = torch.cat([torch.randn(int(unseen.sum()), 4, generator=g),
                                   torch.zeros(int(unseen.sum()), 1)], -1)
    assert not torch.equal(noisy, observation)
    torch.testing.assert_close(actor(noisy)[0], action)
    near = noisy.clone()
    near[..., 6:6 + 2 * others].reshape(K, 4, others, 2)[sets.neighbour_mask] *= 0.5
    assert not torch.allclose(actor(near)[0], action)


# ----------------------------------------------------------------------------- any number of robots
def test_one_set_of_weights_flies_3_6_and_10_robots() -> None:
    torch.manual_seed(0)
    policies = {n: make_set_actor(Bounded(-2.0, 2.0, shape=(n, ACT)), rho_c=RHO_C, **WIDTHS) for n in (3, 6, 10)}
    critics = {n: make_set_critic(ACT, rho_c=RHO_C, **WIDTHS) for n in (3, 6, 10)}
    for modules in (policies, critics):
        shapes = {n: {k: v.shape for k, v in module.state_dict().items()} for n, module in modules.items()}
        assert shapes[3] == shapes[6] == shapes[10]
        for n in (6, 10):
            modules[n].load_state_dict(modules[3].state_dict())
    for n in (3, 6, 10):
        observation = flat_observation(flock(n, 2, seed=n))
        td = TensorDict({OBS_KEY: observation}, [K])
        policies[n](td)
        torch.testing.assert_close(td[ACT_KEY], policies[3].module(observation)[0])
        assert critics[n](td)["agents", "state_action_value"].shape == (K, n, 1)


def test_a_robot_out_of_everyones_range_changes_no_other_action(actor: DeepSetsActor) -> None:
    state = flock(3, 2)
    action, _ = actor(flat_observation(state))
    bigger = dict(state)
    bigger["pos"] = torch.cat([state["pos"], torch.full((K, 1, 2), 5.0)], 1)
    bigger["vel"] = torch.cat([state["vel"], torch.randn(K, 1, 2)], 1)
    torch.testing.assert_close(actor(flat_observation(bigger))[0][:, :3], action, **CLOSE)


# ----------------------------------------------------------------------------- MADDPG
def set_loss(n: int = 3, m: int = 2, reg: float = 0.05) -> tuple[MADDPGLoss, TensorDict]:
    torch.manual_seed(0)
    actor = make_set_actor(Bounded(-2.0, 2.0, shape=(n, ACT)), rho_c=RHO_C, **WIDTHS)
    critic = make_set_critic(ACT, rho_c=RHO_C, **WIDTHS)
    loss = MADDPGLoss(actor, critic, gamma=0.9, actor_regularization=reg, n_agents=n)
    g = torch.Generator().manual_seed(1)
    batch = TensorDict({
        OBS_KEY: flat_observation(flock(n, m, seed=2)),
        ACT_KEY: torch.rand(K, n, ACT, generator=g) * 4 - 2,
        ("next", *OBS_KEY): flat_observation(flock(n, m, seed=3)),
        ("next", "agents", "reward"): torch.randn(K, n, 1, generator=g),
        ("next", "terminated"): torch.zeros(K, 1, dtype=torch.bool),
        ("next", "truncated"): torch.zeros(K, 1, dtype=torch.bool),
        ("next", "done"): torch.zeros(K, 1, dtype=torch.bool),
    }, [K])
    return loss, batch


@pytest.mark.parametrize("agent", range(3))
def test_the_actor_loss_is_the_policy_gradient_objective_of_agent_i(agent: int) -> None:
    loss, batch = set_loss()
    actor, critic = loss.actor_network.module, loss.value_network.module
    with torch.no_grad():
        action, param = actor(batch[OBS_KEY])
        joint = batch[ACT_KEY].clone()
        joint[:, agent] = action[:, agent]
        expected = -critic(batch[OBS_KEY], joint)[:, agent].mean() + 0.05 * param[:, agent].square().mean()
    torch.testing.assert_close(loss.actor_loss(batch, agent), expected)


def test_losses_reach_the_shared_weights_and_only_them() -> None:
    loss, batch = set_loss()
    assert not loss.uses_agentwise_networks
    assert [id(p) for p in loss.actor_params(0)] == [id(p) for p in loss.actor_params(2)]
    value_loss, abs_td = loss.value_loss(batch, 1)
    assert abs_td.shape == (K,) and torch.isfinite(value_loss)
    value_loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in loss.critic_params(1))
    assert all(p.grad is None for p in loss.actor_params(1))
    for p in loss.parameters():
        p.grad = None
    loss.actor_loss(batch, 1).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in loss.actor_params(1))
    assert all(p.grad is None for p in loss.critic_params(1))


def test_an_optimizer_step_of_one_agent_moves_the_shared_policy() -> None:
    loss, batch = set_loss()
    optimizers = MADDPGOptimizers(loss)
    assert optimizers.actor[0] is optimizers.actor[2]
    before = loss.actor_network.module(batch[OBS_KEY])[0].detach()
    optimizers.step_critic(0, loss.value_loss(batch, 0)[0])
    optimizers.step_actor(0, loss.actor_loss(batch, 0))
    after = loss.actor_network.module(batch[OBS_KEY])[0].detach()
    assert ((after - before).abs()[:, 1:] > 0).any()  # the other robots' actions move too: one policy
    out = loss(batch)
    assert torch.isfinite(out["loss_value"]) and batch["td_error"].shape == (K, 3)


# ----------------------------------------------------------------------------- one robot's row (the fast path)
def test_one_robots_row_is_that_robots_slice_of_the_whole_pass(actor: DeepSetsActor, critic: PooledCritic) -> None:
    observation = flat_observation(flock(5, 3, seed=4))
    action = torch.rand(K, 5, ACT) * 4 - 2
    whole_action, whole_param = actor(observation)
    whole_value = critic(observation, action)
    for i in range(5):
        row_action, row_param = actor.agent_forward(observation, i)
        torch.testing.assert_close(row_action, whole_action[:, i], **CLOSE)
        torch.testing.assert_close(row_param, whole_param[:, i], **CLOSE)
        torch.testing.assert_close(critic.agent_forward(observation, action, i), whole_value[:, i], **CLOSE)


def test_masked_pool_leaves_out_masked_elements_of_any_finite_value() -> None:
    g = torch.Generator().manual_seed(5)
    x, mask = torch.randn(4, 6, 3, generator=g), torch.rand(4, 6, generator=g) > 0.5
    mask[0] = False  # an empty set
    noisy = torch.where(mask.unsqueeze(-1), x, torch.full_like(x, -1e30))
    for pooling in ("mean", "max", "mean_max"):
        assert torch.equal(masked_pool(noisy, mask, pooling), masked_pool(x, mask, pooling))
    assert torch.equal(masked_pool(x, None, "mean_max"), torch.cat([x.mean(-2), x.amax(-2)], -1))


def generic_copy(loss: MADDPGLoss) -> MADDPGLoss:
    """The same loss on the generic path: the whole networks run and agent i's slice is read."""
    from flock_torchrl.objectives.maddpg_networks import TensorDictNetworks

    generic = copy.deepcopy(loss)
    generic.__dict__["_agent_nets"] = TensorDictNetworks(generic, generic.loss_keys, loss.n_agents)
    return generic


def test_the_row_path_trains_as_the_generic_whole_network_path() -> None:
    fast, batch = set_loss(n=4, m=3)
    generic = generic_copy(fast)
    assert fast.uses_set_networks and not generic.uses_set_networks
    torch.testing.assert_close(fast.target_next_action(batch), generic.target_next_action(batch), **CLOSE)
    optimizers = [MADDPGOptimizers(fast), MADDPGOptimizers(generic)]
    for _ in range(2):  # two rounds of Algorithm 1 (robot by robot), the targets soft-updated in between
        for agent in range(4):
            outs = []
            for loss, opt in zip((fast, generic), optimizers):
                value_loss, abs_td = loss.value_loss(batch, agent)
                opt.step_critic(agent, value_loss)
                actor_loss = loss.actor_loss(batch, agent)
                opt.step_actor(agent, actor_loss)
                outs.append((value_loss.detach(), abs_td, actor_loss.detach()))
            for a, b in zip(*outs):
                torch.testing.assert_close(a, b, **CLOSE)
        for loss in (fast, generic):
            for target, online in ((loss.target_actor_network_params, loss.actor_network_params),
                                   (loss.target_value_network_params, loss.value_network_params)):
                target.lerp_(online.detach(), 0.5)
    for a, b in zip(fast.parameters(), generic.parameters()):
        torch.testing.assert_close(a, b, **CLOSE)
