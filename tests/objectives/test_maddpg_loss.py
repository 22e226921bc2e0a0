"""MADDPGLoss: targets, gradients, priorities, target updates, per-agent optimizers."""

from __future__ import annotations

import copy
import warnings

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate

from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
from flock_torchrl.objectives import ForeachSoftUpdate, MADDPGLoss, MADDPGOptimizers

OBS, ACT, GAMMA = 4, 2, 0.9


@pytest.fixture(autouse=True)
def _no_updater_warning():
    # TorchRL warns when a loss with target params has no updater yet; most tests don't need one
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No target network updater")
        yield


def make_loss(
    n: int = 2, *, share: bool = False, reg: float = 0.0, seed: int = 0, **kwargs: object
) -> MADDPGLoss:
    torch.manual_seed(seed)
    actor = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(n, ACT)), OBS, share_params=share, num_cells=16)
    critic = make_maddpg_critic(n, OBS, ACT, share_params=share, num_cells=16)
    return MADDPGLoss(actor, critic, gamma=GAMMA, actor_regularization=reg, **kwargs)


def make_batch(
    n: int = 2,
    k: int = 3,
    *,
    seed: int = 1,
    terminated: torch.Tensor | None = None,
    truncated: torch.Tensor | None = None,
) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    terminated = torch.zeros(k, 1, dtype=torch.bool) if terminated is None else terminated
    truncated = torch.zeros(k, 1, dtype=torch.bool) if truncated is None else truncated
    return TensorDict(
        {
            ("agents", "observation"): torch.randn(k, n, OBS, generator=g),
            ("agents", "action"): torch.rand(k, n, ACT, generator=g) * 2 - 1,
            ("next", "agents", "observation"): torch.randn(k, n, OBS, generator=g),
            ("next", "agents", "reward"): torch.randn(k, n, 1, generator=g),
            ("next", "terminated"): terminated,
            ("next", "truncated"): truncated,
            ("next", "done"): terminated | truncated,
        },
        [k],
    )


def critic_net(loss: MADDPGLoss, agent: int) -> nn.Sequential:
    return loss.value_network.module.mlp.network(agent)


def set_constant_critics(loss: MADDPGLoss, online: float, target: float) -> None:
    """Makes every Q_i output ``online`` and every target Q'_i output ``target`` (zero last weights, set bias)."""
    last = len(critic_net(loss, 0)) - 1
    with torch.no_grad():
        for agent in range(loss.n_agents):
            net = critic_net(loss, agent)
            net[last].weight.zero_()
            net[last].bias.fill_(online)
            prefix = ("module", "mlp", "agent_networks", str(agent), str(last))
            loss.target_value_network_params[(*prefix, "weight")].zero_()
            loss.target_value_network_params[(*prefix, "bias")].fill_(target)


def independent_copies(loss: MADDPGLoss) -> tuple[nn.Module, nn.Module, nn.Module, nn.Module]:
    """Online and target actor/critic modules rebuilt from the loss's parameter TensorDicts."""
    actor, critic = copy.deepcopy(loss.actor_network), copy.deepcopy(loss.value_network)
    target_actor, target_critic = copy.deepcopy(loss.actor_network), copy.deepcopy(loss.value_network)
    loss.target_actor_network_params.data.clone().to_module(target_actor)
    loss.target_value_network_params.data.clone().to_module(target_critic)
    return actor.module, critic.module, target_actor.module, target_critic.module


def perturb(module_params: list[nn.Parameter], scale: float = 0.1) -> None:
    with torch.no_grad():
        for p in module_params:
            p.add_(torch.randn_like(p) * scale)


# ----------------------------------------------------------------------------- critic target
def test_critic_target_by_hand_with_constant_networks() -> None:
    loss = make_loss(n=2)
    set_constant_critics(loss, online=0.5, target=2.0)
    batch = make_batch(n=2, k=3)
    for agent in range(2):
        value, abs_td = loss.value_loss(batch, agent)
        reward = batch["next", "agents", "reward"][:, agent, 0]
        y = reward + GAMMA * 2.0
        delta = 0.5 - y
        torch.testing.assert_close(abs_td, delta.abs())
        torch.testing.assert_close(value, delta.square().mean())


def test_critic_target_uses_target_actors_and_target_critic() -> None:
    loss = make_loss(n=2)
    # make online and target networks differ, so that using the wrong one is visible
    perturb([p for i in range(2) for p in loss.actor_params(i) + loss.critic_params(i)], scale=0.5)
    actor, critic, target_actor, target_critic = independent_copies(loss)
    batch = make_batch(n=2, k=3)
    obs, act = batch["agents", "observation"], batch["agents", "action"]
    next_obs = batch["next", "agents", "observation"]
    with torch.no_grad():
        next_action = target_actor(next_obs)
        next_q = target_critic(next_obs, next_action)  # [K, N, 1]
        q = critic(obs, act)
    assert not torch.allclose(next_action, actor(next_obs))
    for agent in range(2):
        y = batch["next", "agents", "reward"][:, agent] + GAMMA * next_q[:, agent]
        delta = (q[:, agent] - y).squeeze(-1)
        value, abs_td = loss.value_loss(batch, agent)
        torch.testing.assert_close(abs_td, delta.abs())
        torch.testing.assert_close(value, delta.square().mean())
    torch.testing.assert_close(loss.target_next_action(batch), next_action)


def test_terminated_does_not_bootstrap_but_truncated_does() -> None:
    loss = make_loss(n=2)
    set_constant_critics(loss, online=0.0, target=3.0)
    terminated = torch.tensor([[True], [False], [False]])
    truncated = torch.tensor([[False], [True], [False]])
    batch = make_batch(n=2, k=3, terminated=terminated, truncated=truncated)
    _, abs_td = loss.value_loss(batch, agent=1)
    reward = batch["next", "agents", "reward"][:, 1, 0]
    expected = torch.stack([reward[0], reward[1] + GAMMA * 3.0, reward[2] + GAMMA * 3.0]).abs()
    torch.testing.assert_close(abs_td, expected)
    # done is ignored: marking everything done but nothing terminated changes nothing
    batch_done = batch.clone()
    batch_done["next", "done"] = torch.ones(3, 1, dtype=torch.bool)
    batch_done["next", "terminated"] = torch.zeros(3, 1, dtype=torch.bool)
    _, abs_td_done = loss.value_loss(batch_done, agent=1)
    torch.testing.assert_close(abs_td_done, (reward + GAMMA * 3.0).abs())


def test_per_agent_terminated_flags_are_read_per_agent() -> None:
    loss = make_loss(n=2)
    set_constant_critics(loss, online=0.0, target=1.0)
    batch = make_batch(n=2, k=3)
    batch["next", "terminated"] = torch.tensor([[True, False]] * 3).unsqueeze(-1)  # [K, N, 1]
    reward = batch["next", "agents", "reward"]
    torch.testing.assert_close(loss.value_loss(batch, 0)[1], reward[:, 0, 0].abs())
    torch.testing.assert_close(loss.value_loss(batch, 1)[1], (reward[:, 1, 0] + GAMMA).abs())


def test_importance_weights_follow_eq_11() -> None:
    loss = make_loss(n=2)
    batch = make_batch(n=2, k=5)
    plain, abs_td = loss.value_loss(batch, agent=0)
    torch.testing.assert_close(plain, abs_td.square().mean())
    weight = torch.tensor([1.0, 0.5, 0.25, 0.0, 2.0])
    batch["priority_weight"] = weight
    weighted, abs_td_w = loss.value_loss(batch, agent=0)
    torch.testing.assert_close(abs_td_w, abs_td)  # the priority is |δ|, unweighted
    torch.testing.assert_close(weighted, (weight * abs_td.square()).mean())
    assert not torch.isclose(weighted, plain)
    ignoring = make_loss(n=2, use_prioritized_weights=False)
    torch.testing.assert_close(ignoring.value_loss(batch, agent=0)[0], plain)
    batch["priority_weight"] = torch.ones(5, 2)
    with pytest.raises(ValueError, match="one weight per transition"):
        loss.value_loss(batch, agent=0)


def test_required_priority_weight_raises_when_missing() -> None:
    loss = make_loss(n=2, use_prioritized_weights=True)
    with pytest.raises(KeyError, match="priority_weight"):
        loss.value_loss(make_batch(n=2), agent=0)


def test_cached_target_actions_give_identical_losses() -> None:
    loss = make_loss(n=3)
    batch = make_batch(n=3, k=6)
    next_action = loss.target_next_action(batch)
    assert not next_action.requires_grad
    for agent in range(3):
        a = loss.value_loss(batch, agent)
        b = loss.value_loss(batch, agent, next_action=next_action)
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


# ----------------------------------------------------------------------------- gradients
def _grads_present(params: list[nn.Parameter]) -> bool:
    return any(p.grad is not None and p.grad.abs().sum() > 0 for p in params)


@pytest.mark.parametrize("agent", [0, 1, 2])
def test_actor_loss_gradient_reaches_only_actor_i(agent: int) -> None:
    loss = make_loss(n=3, reg=1e-3)
    loss.actor_loss(make_batch(n=3, k=8), agent).backward()
    for j in range(3):
        assert _grads_present(loss.actor_params(j)) == (j == agent)
        assert all(p.grad is None for p in loss.critic_params(j))  # critic evaluated with detached params
    assert all(p.grad is None for p in loss.target_actor_network_params.values(True, True))


@pytest.mark.parametrize("agent", [0, 1, 2])
def test_value_loss_gradient_reaches_only_critic_i(agent: int) -> None:
    loss = make_loss(n=3)
    loss.value_loss(make_batch(n=3, k=8), agent)[0].backward()
    for j in range(3):
        assert _grads_present(loss.critic_params(j)) == (j == agent)
        assert all(p.grad is None for p in loss.actor_params(j))


def test_actor_loss_replaces_only_agent_i_action() -> None:
    loss = make_loss(n=3, reg=0.0)
    actor, critic, _, _ = independent_copies(loss)
    batch = make_batch(n=3, k=8)
    obs, act = batch["agents", "observation"], batch["agents", "action"]
    with torch.no_grad():
        policy_action = actor(obs)
        for agent in range(3):
            joint = act.clone()
            joint[:, agent] = policy_action[:, agent]
            expected = -critic(obs, joint)[:, agent].mean()
            torch.testing.assert_close(loss.actor_loss(batch, agent), expected)


def test_actor_regularizer_is_mean_squared_pre_activation() -> None:
    plain, regularized = make_loss(n=2, reg=0.0), make_loss(n=2, reg=0.1)
    batch = make_batch(n=2, k=8)
    param = plain.actor_network.module.mlp(batch["agents", "observation"])[:, 1]
    difference = regularized.actor_loss(batch, 1) - plain.actor_loss(batch, 1)
    torch.testing.assert_close(difference, 0.1 * param.square().mean())


def test_a_loss_built_by_hand_is_the_trainers_loss() -> None:
    from flock_torchrl.build import make_env, make_loss as build_loss
    from flock_torchrl.hydra_app import compose

    cfg = compose([])
    trainers = build_loss(cfg, make_env(cfg.env, num_envs=1, seed=0, device="cpu"))
    actor = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(2, ACT)), OBS)
    by_hand = MADDPGLoss(actor, make_maddpg_critic(2, OBS, ACT))
    assert by_hand.actor_regularization == trainers.actor_regularization == cfg.algorithm.actor_regularization
    assert by_hand.gamma == trainers.gamma == cfg.algorithm.gamma


# ----------------------------------------------------------------------------- forward (shared sample)
def test_forward_sums_agent_losses_and_writes_td_error_per_agent() -> None:
    loss = make_loss(n=3, reg=1e-3)
    batch = make_batch(n=3, k=5)
    batch["priority_weight"] = torch.rand(5)
    out = loss(batch)
    value = [loss.value_loss(batch, i) for i in range(3)]
    actor = [loss.actor_loss(batch, i) for i in range(3)]
    assert batch["td_error"].shape == (5, 3)
    torch.testing.assert_close(batch["td_error"], torch.stack([v[1] for v in value], -1))
    assert not batch["td_error"].requires_grad
    torch.testing.assert_close(out["loss_value"], sum(v[0] for v in value))
    torch.testing.assert_close(out["loss_actor"], sum(actor))
    torch.testing.assert_close(out["value_loss_per_agent"], torch.stack([v[0] for v in value]).detach())
    assert out["loss_value"].requires_grad and out["loss_actor"].requires_grad
    # one backward of the sum gives each agent exactly its own gradient
    (out["loss_value"] + out["loss_actor"]).backward()
    sum_grads = [p.grad.clone() for p in loss.critic_params(1) + loss.actor_params(1)]
    for p in loss.parameters():
        p.grad = None
    (loss.value_loss(batch, 1)[0] + loss.actor_loss(batch, 1)).backward()
    for g, p in zip(sum_grads, loss.critic_params(1) + loss.actor_params(1), strict=True):
        torch.testing.assert_close(g, p.grad)


def test_td_error_works_with_the_replay_buffer_update() -> None:
    from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

    torch.manual_seed(0)
    loss = make_loss(n=2)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(32), sampler=PrioritizedSampler(32, alpha=0.7, beta=0.5), priority_key="td_error",
        batch_size=8,
    )
    rb.extend(make_batch(n=2, k=32))
    sample = rb.sample()
    loss(sample)
    assert sample["td_error"].shape[0] == 8 and bool((sample["td_error"] >= 0).all())
    rb.update_tensordict_priority(sample)  # reduces [K, N] over agents
    abs_td_error = loss.value_loss(sample, 0)[1]  # per-agent path: priorities via update_priority
    assert abs_td_error.shape == (8,) and bool((abs_td_error >= 0).all())
    rb.update_priority(sample["index"], abs_td_error)
    # the priorities took: a transition given a huge |δ| (the rest of the batch ~0) is drawn in nearly every sample.
    # The batch is drawn with replacement, so the update goes through its distinct indices: a repeated index given
    # 0 after 1e6 would overwrite it.
    distinct = sample["index"].unique()
    big = torch.zeros(distinct.numel())
    big[0] = 1e6
    rb.update_priority(distinct, big)
    drawn = torch.cat([rb.sample()["index"] for _ in range(20)])
    assert (drawn == distinct[0]).float().mean() > 0.9


def test_batch_dims_beyond_one_are_supported() -> None:
    loss = make_loss(n=2)
    batch = make_batch(n=2, k=6)
    flat_value, flat_td = loss.value_loss(batch, 1)
    value, td = loss.value_loss(batch.reshape(2, 3), 1)
    torch.testing.assert_close(value, flat_value)
    torch.testing.assert_close(td.reshape(-1), flat_td)
    torch.testing.assert_close(loss.actor_loss(batch.reshape(2, 3), 0), loss.actor_loss(batch, 0))


# ----------------------------------------------------------------------------- target updates
@pytest.mark.parametrize("updater_class", [SoftUpdate, ForeachSoftUpdate])
def test_soft_update_moves_targets_by_tau(updater_class: type[SoftUpdate]) -> None:
    loss = make_loss(n=2)
    updater = updater_class(loss, tau=0.01)
    perturb([p for i in range(2) for p in loss.actor_params(i) + loss.critic_params(i)], scale=1.0)
    before = loss.target_value_network_params.data.clone()
    before_actor = loss.target_actor_network_params.data.clone()
    batch = make_batch(n=2)
    updater.step()
    key = ("module", "mlp", "agent_networks", "1", "2", "weight")
    source = loss.value_network_params[key]
    torch.testing.assert_close(loss.target_value_network_params[key], before[key] + 0.01 * (source - before[key]))
    actor_key = ("module", "mlp", "agent_networks", "0", "0", "bias")
    torch.testing.assert_close(
        loss.target_actor_network_params[actor_key],
        before_actor[actor_key] + 0.01 * (loss.actor_network_params[actor_key] - before_actor[actor_key]),
    )
    # the loss computes its targets with the updated tensors
    _, _, target_actor, target_critic = independent_copies(loss)
    with torch.no_grad():
        next_obs = batch["next", "agents", "observation"]
        next_q = target_critic(next_obs, target_actor(next_obs))[:, 0]
    torch.testing.assert_close(loss.target_next_action(batch), target_actor(next_obs).detach())
    q = critic_net(loss, 0)(torch.cat([batch["agents", "observation"], batch["agents", "action"]], -1).flatten(1))
    y = batch["next", "agents", "reward"][:, 0] + GAMMA * next_q
    torch.testing.assert_close(loss.value_loss(batch, 0)[1], (q - y).squeeze(-1).abs().detach())


def test_foreach_soft_update_equals_soft_update() -> None:
    a, b = make_loss(n=3, seed=5), make_loss(n=3, seed=5)
    ua, ub = SoftUpdate(a, tau=0.05), ForeachSoftUpdate(b, tau=0.05)
    for loss in (a, b):
        torch.manual_seed(9)
        perturb([p for i in range(3) for p in loss.actor_params(i) + loss.critic_params(i)], scale=1.0)
    for _ in range(3):
        ua.step()
        ub.step()
    for key, value in a.target_value_network_params.items(True, True):
        torch.testing.assert_close(b.target_value_network_params[key], value, rtol=1e-6, atol=1e-7)
    assert not any(t.requires_grad for t in b.target_actor_network_params.values(True, True))


# ----------------------------------------------------------------------------- optimizers
def test_stepping_agent_i_leaves_agent_j_unchanged_even_with_adam_momentum() -> None:
    loss = make_loss(n=3)
    optimizers = MADDPGOptimizers(loss, actor_lr=0.01, critic_lr=0.01, max_grad_norm=0.5)
    batch = make_batch(n=3, k=16)
    for agent in range(3):  # every agent gets non-zero Adam moments
        optimizers.step_critic(agent, loss.value_loss(batch, agent)[0])
        optimizers.step_actor(agent, loss.actor_loss(batch, agent))
    frozen = {j: [p.detach().clone() for p in loss.actor_params(j) + loss.critic_params(j)] for j in (1, 2)}
    moved = [p.detach().clone() for p in loss.actor_params(0) + loss.critic_params(0)]
    for _ in range(3):
        optimizers.step_critic(0, loss.value_loss(batch, 0)[0])
        optimizers.step_actor(0, loss.actor_loss(batch, 0))
    for j, saved in frozen.items():
        for before, p in zip(saved, loss.actor_params(j) + loss.critic_params(j), strict=True):
            assert torch.equal(before, p)
    assert any(not torch.equal(b, p) for b, p in zip(moved, loss.actor_params(0) + loss.critic_params(0), strict=True))


def test_grad_norm_is_clipped_per_agent() -> None:
    loss = make_loss(n=2)
    optimizers = MADDPGOptimizers(loss, max_grad_norm=0.01)
    batch = make_batch(n=2, k=16)
    batch["next", "agents", "reward"] *= 100.0  # large TD errors, large gradient
    norm = optimizers.step_critic(1, loss.value_loss(batch, 1)[0])
    assert norm > 0.01
    clipped = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in loss.critic_params(1)]))
    assert clipped == pytest.approx(0.01, rel=1e-3)


def test_optimizer_state_dict_round_trip() -> None:
    loss = make_loss(n=2)
    optimizers = MADDPGOptimizers(loss)
    optimizers.step_critic(0, loss.value_loss(make_batch(n=2), 0)[0])
    state = optimizers.state_dict()
    assert len(state["critic"]) == 2
    fresh = MADDPGOptimizers(loss)
    fresh.load_state_dict(state)
    assert fresh.critic[0].state_dict()["state"][0]["step"] == 1


# ----------------------------------------------------------------------------- keys, sharing, misc
def test_set_keys_renames_every_input() -> None:
    loss, renamed = make_loss(n=2), make_loss(n=2)
    renamed.set_keys(
        observation=("robots", "obs"),
        action=("robots", "force"),
        reward=("robots", "r"),
        terminated="term",
        priority="prio",
        priority_weight="w",
    )
    batch = make_batch(n=2, k=4)
    batch["priority_weight"] = torch.rand(4)
    other = TensorDict(
        {
            ("robots", "obs"): batch["agents", "observation"],
            ("robots", "force"): batch["agents", "action"],
            ("next", "robots", "obs"): batch["next", "agents", "observation"],
            ("next", "robots", "r"): batch["next", "agents", "reward"],
            ("next", "term"): batch["next", "terminated"],
            "w": batch["priority_weight"],
        },
        [4],
    )
    out, out_renamed = loss(batch), renamed(other)
    torch.testing.assert_close(out_renamed["loss_value"], out["loss_value"])
    torch.testing.assert_close(out_renamed["loss_actor"], out["loss_actor"])
    torch.testing.assert_close(other["prio"], batch["td_error"])
    assert ("next", "term") in renamed.in_keys and "w" in renamed.in_keys
    with pytest.raises(ValueError, match="not an accepted"):
        renamed.set_keys(observations="x")


def test_parameter_sharing_uses_one_network_and_one_optimizer() -> None:
    loss = make_loss(n=3, share=True)
    assert [id(p) for p in loss.actor_params(0)] == [id(p) for p in loss.actor_params(2)]
    assert [id(p) for p in loss.critic_params(0)] == [id(p) for p in loss.critic_params(1)]
    optimizers = MADDPGOptimizers(loss)
    assert optimizers.actor[0] is optimizers.actor[2] and len(optimizers.state_dict()["critic"]) == 1
    batch = make_batch(n=3, k=8)
    out = loss(batch)
    assert batch["td_error"].shape == (8, 3)
    # the shared critic still distinguishes agents (one-hot id): different values per agent
    assert not torch.allclose(out["value_loss_per_agent"][0], out["value_loss_per_agent"][1])
    before = [p.detach().clone() for p in loss.actor_params(0)]
    optimizers.step_actor(1, loss.actor_loss(batch, 1))
    assert any(not torch.equal(b, p) for b, p in zip(before, loss.actor_params(0), strict=True))
    updater = ForeachSoftUpdate(loss, tau=0.5)
    updater.step()


def test_everything_is_deterministic_with_seeds() -> None:
    def run() -> list[torch.Tensor]:
        loss = make_loss(n=2, seed=3, reg=1e-3)
        optimizers = MADDPGOptimizers(loss)
        updater = SoftUpdate(loss, tau=0.01)
        for round_ in range(3):
            batch = make_batch(n=2, k=16, seed=10 + round_)
            for agent in range(2):
                optimizers.step_critic(agent, loss.value_loss(batch, agent)[0])
                optimizers.step_actor(agent, loss.actor_loss(batch, agent))
            updater.step()
        return [t.clone() for t in loss.state_dict().values()]

    first, second = run(), run()
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))


def test_state_dict_round_trip_restores_targets() -> None:
    loss = make_loss(n=2, seed=0)
    SoftUpdate(loss, tau=0.3)
    perturb([p for i in range(2) for p in loss.actor_params(i) + loss.critic_params(i)], scale=1.0)
    fresh = make_loss(n=2, seed=1)
    batch = make_batch(n=2)
    fresh.value_loss(batch, 0)  # builds fresh's target cache before loading
    fresh.load_state_dict(loss.state_dict())
    for agent in range(2):
        torch.testing.assert_close(fresh.value_loss(batch, agent), loss.value_loss(batch, agent))
        torch.testing.assert_close(fresh.actor_loss(batch, agent), loss.actor_loss(batch, agent))


@pytest.mark.parametrize("share", [False, True])
def test_dtype_cast_reaches_modules_buffers_and_targets(share: bool) -> None:
    """A dtype cast goes through the same ``_apply`` path as ``loss.to(device)``."""
    loss = make_loss(n=2, share=share).double()
    assert loss.actor_network.module.scale.dtype == torch.float64  # buffers of the directly-called networks
    if share:
        assert loss.value_network.module.mlp._agent_eye.dtype == torch.float64
    assert all(t.dtype == torch.float64 for t in loss.target_value_network_params.values(True, True))
    batch = make_batch(n=2).apply(lambda t: t.double() if t.is_floating_point() else t)
    value, abs_td = loss.value_loss(batch, 0)
    assert value.dtype == torch.float64 and abs_td.dtype == torch.float64
    assert loss.target_next_action(batch).dtype == torch.float64
    assert loss.actor_loss(batch, 1).dtype == torch.float64


def test_loading_a_state_dict_reaches_the_network_buffers() -> None:
    loss = make_loss(n=2)
    state = loss.state_dict()
    state["actor_network_params.module.scale"] = state["actor_network_params.module.scale"] * 0.5
    loss.load_state_dict(state)
    assert torch.all(loss.actor_network.module.scale == 0.5)


def test_make_value_estimator_sets_gamma() -> None:
    loss = make_loss(n=2)
    set_constant_critics(loss, online=0.0, target=1.0)
    batch = make_batch(n=2)
    loss.make_value_estimator(gamma=0.5)
    reward = batch["next", "agents", "reward"][:, 0, 0]
    torch.testing.assert_close(loss.value_loss(batch, 0)[1], (reward + 0.5).abs())
    with pytest.raises(NotImplementedError):
        from torchrl.objectives.utils import ValueEstimators

        loss.make_value_estimator(ValueEstimators.GAE)


def test_validation_errors() -> None:
    actor = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(2, ACT)), OBS)
    critic = make_maddpg_critic(2, OBS, ACT)
    with pytest.raises(TypeError, match="actor_network must be a TensorDictModule"):
        MADDPGLoss(nn.Linear(OBS, ACT), critic)
    with pytest.raises(ValueError, match="disagree"):
        MADDPGLoss(actor, make_maddpg_critic(3, OBS, ACT))
    with pytest.raises(ValueError, match="gamma"):
        MADDPGLoss(actor, critic, gamma=1.5)
    loss = MADDPGLoss(actor, critic)
    with pytest.raises(ValueError, match="agent must be"):
        loss.value_loss(make_batch(n=2), agent=2)
    with pytest.raises(ValueError, match="max_grad_norm"):
        MADDPGOptimizers(loss, max_grad_norm=0.0)


@pytest.mark.integration
def test_maddpg_learns_a_one_step_cooperative_bandit() -> None:
    """End to end: actions move from ~0 (error 0.4) to the reward maximizer a* = (0.5, -0.3) of every agent."""
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny ops: intra-op threads only add contention on a shared machine
    try:
        _train_bandit(rounds=ROUNDS, k=64)
    finally:
        torch.set_num_threads(threads)


ROUNDS = 300


def _train_bandit(rounds: int, k: int) -> None:
    n = 2
    actor = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(n, ACT)), OBS, num_cells=32)
    critic = make_maddpg_critic(n, OBS, ACT, num_cells=32)
    loss = MADDPGLoss(actor, critic, gamma=0.95)
    optimizers = MADDPGOptimizers(loss, actor_lr=2e-3, critic_lr=2e-2, max_grad_norm=0.5)
    updater = SoftUpdate(loss, tau=0.05)
    best = torch.tensor([0.5, -0.3])
    for _ in range(rounds):
        obs = torch.randn(k, n, OBS)
        action = torch.rand(k, n, ACT) * 2 - 1
        reward = -(action - best).square().sum(-1, keepdim=True)  # [K, N, 1]
        batch = TensorDict(
            {
                ("agents", "observation"): obs,
                ("agents", "action"): action,
                ("next", "agents", "observation"): torch.randn(k, n, OBS),
                ("next", "agents", "reward"): reward,
                ("next", "terminated"): torch.ones(k, 1, dtype=torch.bool),
            },
            [k],
        )
        for agent in range(n):
            optimizers.step_critic(agent, loss.value_loss(batch, agent)[0])
            optimizers.step_actor(agent, loss.actor_loss(batch, agent))
        updater.step()
    with torch.no_grad():
        policy_action = actor.module(torch.randn(256, n, OBS))
    assert (policy_action - best).abs().mean() < 0.15


def test_lr_scale_sets_every_rate_relative_to_its_initial_value() -> None:
    loss = make_loss(n=2)
    optimizers = MADDPGOptimizers(loss, actor_lr=0.01, critic_lr=0.002)
    optimizers.set_lr_scale(0.25)
    optimizers.set_lr_scale(0.5)  # relative to the initial rates, not compounded
    assert [g["lr"] for opt in optimizers.actor for g in opt.param_groups] == pytest.approx([0.005, 0.005])
    assert [g["lr"] for opt in optimizers.critic for g in opt.param_groups] == pytest.approx([0.001, 0.001])
    with pytest.raises(ValueError, match="lr scale must be in \\(0, 1\\], got 0.0"):
        optimizers.set_lr_scale(0.0)
