"""MADDPGLoss with TorchRL's stock modules: same losses and gradients as the project's modules on the same weights.

The stock networks are the ones TorchRL's multi-agent MADDPG example builds: a decentralized ``MultiAgentMLP``
policy inside a ``ProbabilisticActor`` with ``TanhDelta``, and a ``ValueOperator`` over a centralized
``MultiAgentMLP``. ``MultiAgentMLP`` stacks every agent's weights into one tensor per layer (agent ``i`` owns
row ``i``); the project's ``PerAgentMLP`` keeps one ``torchrl.modules.MLP`` per agent with the same layer layout,
so copying weights is a per-agent, per-layer assignment.
"""

from __future__ import annotations

import copy
import warnings

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import Actor, MultiAgentMLP, ProbabilisticActor, TanhDelta, ValueOperator
from torchrl.objectives import SoftUpdate

from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
from flock_torchrl.objectives import ForeachSoftUpdate, MADDPGLoss, MADDPGOptimizers

N, OBS, ACT, CELLS, GAMMA, K = 3, 4, 2, 16, 0.9, 8
OBS_KEY, ACT_KEY, VALUE_KEY = ("agents", "observation"), ("agents", "action"), ("agents", "state_action_value")
# where each kind of network keeps layer `l` of agent `i` (prefix, then the agent index goes in or not)
PROJECT_ACTOR, PROJECT_CRITIC = ("module", "mlp", "agent_networks"), ("module", "mlp", "agent_networks")
STOCK_ACTOR, STOCK_CRITIC = ("module", "0", "module", "params"), ("module", "params")
FLOAT = {"rtol": 1e-5, "atol": 1e-6}  # TanhDelta adds and removes the box centre: a few ulps of rounding


@pytest.fixture(autouse=True)
def _no_updater_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No target network updater")
        yield


def action_spec(low: float, high: float) -> Composite:
    return Composite({ACT_KEY: Bounded(low, high, shape=(N, ACT))})


def stock_policy(low: float = -2.0, high: float = 2.0) -> ProbabilisticActor:
    """TorchRL's example MADDPG policy: MultiAgentMLP -> ("agents", "param") -> TanhDelta in [low, high]."""
    net = MultiAgentMLP(n_agent_inputs=OBS, n_agent_outputs=ACT, n_agents=N, centralized=False, share_params=False,
                        depth=2, num_cells=CELLS, activation_class=nn.ReLU)
    spec = action_spec(low, high)
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=[OBS_KEY], out_keys=[("agents", "param")]),
        spec=spec, in_keys=[("agents", "param")], out_keys=[ACT_KEY], distribution_class=TanhDelta,
        distribution_kwargs={"low": spec[ACT_KEY].space.low, "high": spec[ACT_KEY].space.high}, return_log_prob=False,
    )


def stock_critic_net() -> MultiAgentMLP:
    return MultiAgentMLP(n_agent_inputs=OBS + ACT, n_agent_outputs=1, n_agents=N, centralized=True,
                         share_params=False, depth=2, num_cells=CELLS, activation_class=nn.ReLU)


def stock_critic() -> ValueOperator:
    """TorchRL's example critic: a ValueOperator reading observation and action, one centralized Q per agent."""
    return ValueOperator(stock_critic_net(), in_keys=[OBS_KEY, ACT_KEY], out_keys=[VALUE_KEY])


def stock_critic_on_a_joint_key() -> TensorDictSequential:
    """The same critic reading one concatenated observation+action key, written by a small TensorDictModule."""
    joint = TensorDictModule(lambda obs, act: torch.cat([obs, act], -1), in_keys=[OBS_KEY, ACT_KEY],
                             out_keys=[("agents", "obs_action")])
    return TensorDictSequential(joint, ValueOperator(stock_critic_net(), in_keys=[("agents", "obs_action")],
                                                     out_keys=[VALUE_KEY]))


def project_loss(low: float = -2.0, high: float = 2.0, reg: float = 1e-3) -> MADDPGLoss:
    actor = make_maddpg_actor(Bounded(low, high, shape=(N, ACT)), OBS, num_cells=CELLS)
    critic = make_maddpg_critic(N, OBS, ACT, num_cells=CELLS)
    return MADDPGLoss(actor, critic, gamma=GAMMA, actor_regularization=reg)


def copy_weights(project: TensorDictBase, stock: TensorDictBase, project_prefix: tuple, stock_prefix: tuple,
                 bias_shift: torch.Tensor | None = None) -> None:
    """Writes agent ``i``'s layer tensors of a PerAgentMLP into row ``i`` of the stacked MultiAgentMLP tensors.

    ``bias_shift`` ``[N, out]`` is added to the last layer's bias (see ``test_tanh_delta_centres_...``).
    """
    depth = len(stock_prefix)
    layers = sorted({key[depth] for key in stock.keys(True, True) if key[:depth] == stock_prefix}, key=int)
    with torch.no_grad():
        for layer in layers:
            for name in ("weight", "bias"):
                stacked = stock.get((*stock_prefix, layer, name))
                for agent in range(N):
                    stacked[agent].copy_(project.get((*project_prefix, str(agent), layer, name)))
            if bias_shift is not None and layer == layers[-1]:
                stock.get((*stock_prefix, layer, "bias")).add_(bias_shift)


def matched_losses(critic: TensorDictModule | None = None, *, low: float = -2.0, high: float = 2.0,
                   reg: float = 1e-3, bias_shift: bool = False) -> tuple[MADDPGLoss, MADDPGLoss]:
    """A project loss with distinct online and target weights, and a stock loss holding the same weights."""
    torch.manual_seed(0)
    project = project_loss(low, high, reg)
    stock = MADDPGLoss(stock_policy(low, high), critic or stock_critic(), gamma=GAMMA, actor_regularization=reg)
    with torch.no_grad():  # targets differ from the online weights, so that mixing them up would show
        for target in (project.target_actor_network_params, project.target_value_network_params):
            for value in target.values(True, True):
                value.add_(0.1 * torch.randn_like(value))
    shift = -torch.full((N, ACT), (high + low) / 2) if bias_shift else None
    critic_prefix = STOCK_CRITIC if critic is None else ("module", "1", "module", "params")
    for kind in ("", "target_"):
        copy_weights(getattr(project, f"{kind}actor_network_params"), getattr(stock, f"{kind}actor_network_params"),
                     PROJECT_ACTOR, STOCK_ACTOR, shift)
        copy_weights(getattr(project, f"{kind}value_network_params"), getattr(stock, f"{kind}value_network_params"),
                     PROJECT_CRITIC, critic_prefix)
    return project, stock


def make_batch(low: float = -2.0, high: float = 2.0, seed: int = 1) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    terminated = torch.tensor([[True], [False]] * (K // 2))
    truncated = torch.tensor([[False], [True], [False], [False]] * (K // 4))
    return TensorDict(
        {
            OBS_KEY: torch.randn(K, N, OBS, generator=g),
            ACT_KEY: low + (high - low) * torch.rand(K, N, ACT, generator=g),
            ("next", *OBS_KEY): torch.randn(K, N, OBS, generator=g),
            ("next", "agents", "reward"): torch.randn(K, N, 1, generator=g),
            ("next", "terminated"): terminated,
            ("next", "truncated"): truncated,
            ("next", "done"): terminated | truncated,
            "priority_weight": torch.rand(K, generator=g),
        },
        [K],
    )


def project_grads(loss: MADDPGLoss, which: str, agent: int) -> list[torch.Tensor]:
    params = loss.actor_params(agent) if which == "actor" else loss.critic_params(agent)
    return [torch.zeros_like(p) if p.grad is None else p.grad for p in params]


def stock_grads(loss: MADDPGLoss, which: str) -> list[torch.Tensor]:
    """The stacked ``[N, ...]`` gradients of the stock network (weights and biases, layer by layer)."""
    params = loss.actor_params(0) if which == "actor" else loss.critic_params(0)
    return [torch.zeros_like(p) if p.grad is None else p.grad for p in params]


def zero_grads(*losses: MADDPGLoss) -> None:
    for loss in losses:
        for p in loss.parameters():
            p.grad = None


def assert_same_agent_grads(project: MADDPGLoss, stock: MADDPGLoss, which: str, agent: int) -> None:
    """Stock row ``agent`` equals the project's agent-``agent`` gradient; every other row is exactly zero."""
    stacked = stock_grads(stock, which)
    assert len(stacked) == len(project_grads(project, which, agent))
    for j in range(N):
        for mine, theirs in zip(project_grads(project, which, j), stacked, strict=True):
            if j == agent:
                assert mine.abs().sum() > 0
                torch.testing.assert_close(theirs[j], mine, **FLOAT)
            else:
                assert not mine.any() and not theirs[j].any()


# ----------------------------------------------------------------------------- the policy's squash
def test_stock_modules_take_the_generic_path_and_the_project_modules_the_fast_one() -> None:
    project, stock = matched_losses()
    assert project.uses_agentwise_networks and not stock.uses_agentwise_networks
    assert stock.n_agents == N


def test_tanh_delta_matches_the_project_squash_for_symmetric_bounds() -> None:
    project, stock = matched_losses()
    batch = make_batch()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = project.actor_network(batch.select(OBS_KEY).clone())[ACT_KEY]
        out = stock.actor_network(batch.select(OBS_KEY).clone())
        pre_activation = project.actor_network.module.mlp(batch[OBS_KEY])
    torch.testing.assert_close(out[ACT_KEY], expected, **FLOAT)
    torch.testing.assert_close(out["agents", "param"], pre_activation, **FLOAT)
    assert expected.abs().max() < 2.0 * 0.99  # not saturated: the comparison tests the whole tanh


def test_tanh_delta_centres_the_tanh_input_for_asymmetric_bounds() -> None:
    # TanhDelta in [c - s, c + s] computes c + s tanh(param + c); the project's actor c + s tanh(param)
    low, high = -1.0, 3.0
    unshifted, _ = matched_losses(low=low, high=high)
    project, stock = matched_losses(low=low, high=high, bias_shift=True)
    _, stock_unshifted = matched_losses(low=low, high=high)
    batch = make_batch(low, high)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = project.actor_network(batch.select(OBS_KEY).clone())[ACT_KEY]
        shifted = stock.actor_network(batch.select(OBS_KEY).clone())[ACT_KEY]
        plain = stock_unshifted.actor_network(batch.select(OBS_KEY).clone())[ACT_KEY]
        param = unshifted.actor_network.module.mlp(batch[OBS_KEY])
    centre, scale = (high + low) / 2, (high - low) / 2
    torch.testing.assert_close(shifted, expected, **FLOAT)
    torch.testing.assert_close(plain, centre + scale * torch.tanh(param + centre), **FLOAT)
    assert (plain - expected).abs().max() > 0.1


# ----------------------------------------------------------------------------- losses and gradients
@pytest.mark.parametrize("agent", range(N))
def test_value_loss_td_error_and_critic_gradient_match(agent: int) -> None:
    project, stock = matched_losses()
    batch = make_batch()
    expected_loss, expected_td = project.value_loss(batch, agent)
    value_loss, td = stock.value_loss(batch, agent)
    torch.testing.assert_close(value_loss, expected_loss, **FLOAT)
    torch.testing.assert_close(td, expected_td, **FLOAT)
    expected_loss.backward()
    value_loss.backward()
    assert_same_agent_grads(project, stock, "critic", agent)
    assert all(p.grad is None for p in stock.actor_params(0))


@pytest.mark.parametrize("agent", range(N))
def test_actor_loss_and_actor_gradient_match(agent: int) -> None:
    project, stock = matched_losses(reg=0.05)  # a large regularizer, so that a wrong param term would show
    batch = make_batch()
    expected = project.actor_loss(batch, agent)
    actual = stock.actor_loss(batch, agent)
    torch.testing.assert_close(actual, expected, **FLOAT)
    expected.backward()
    actual.backward()
    assert_same_agent_grads(project, stock, "actor", agent)
    assert all(p.grad is None for p in stock.critic_params(0))  # the critic is evaluated with detached params


def test_forward_matches_on_the_shared_sample() -> None:
    project, stock = matched_losses()
    batch, same_batch = make_batch(), make_batch()
    expected, actual = project(batch), stock(same_batch)
    for key in ("loss_value", "loss_actor", "value_loss_per_agent", "actor_loss_per_agent", "pred_value",
                "target_value"):
        torch.testing.assert_close(actual[key], expected[key], **FLOAT)
    torch.testing.assert_close(same_batch["td_error"], batch["td_error"], **FLOAT)


def test_critic_reading_a_concatenated_key_matches() -> None:
    project, stock = matched_losses(critic=stock_critic_on_a_joint_key())
    batch = make_batch()
    for agent in range(N):
        torch.testing.assert_close(stock.value_loss(batch, agent)[0], project.value_loss(batch, agent)[0], **FLOAT)
        torch.testing.assert_close(stock.actor_loss(batch, agent), project.actor_loss(batch, agent), **FLOAT)


def test_target_next_action_matches() -> None:
    project, stock = matched_losses()
    batch = make_batch()
    torch.testing.assert_close(stock.target_next_action(batch), project.target_next_action(batch), **FLOAT)
    next_action = stock.target_next_action(batch)
    torch.testing.assert_close(stock.value_loss(batch, 1, next_action=next_action)[0], stock.value_loss(batch, 1)[0])


def test_plain_actor_with_a_tanh_head_matches_unit_bounds() -> None:
    torch.manual_seed(0)
    project = project_loss(-1.0, 1.0, reg=0.0)
    net = MultiAgentMLP(n_agent_inputs=OBS, n_agent_outputs=ACT, n_agents=N, centralized=False, share_params=False,
                        depth=2, num_cells=CELLS, activation_class=nn.ReLU)
    actor = Actor(nn.Sequential(net, nn.Tanh()), in_keys=[OBS_KEY], out_keys=[ACT_KEY], spec=action_spec(-1.0, 1.0))
    stock = MADDPGLoss(actor, stock_critic(), gamma=GAMMA, actor_regularization=0.0)
    copy_weights(project.actor_network_params, stock.actor_network_params, PROJECT_ACTOR,
                 ("module", "0", "params"))
    copy_weights(project.value_network_params, stock.value_network_params, PROJECT_CRITIC, STOCK_CRITIC)
    copy_weights(project.target_actor_network_params, stock.target_actor_network_params, PROJECT_ACTOR,
                 ("module", "0", "params"))
    copy_weights(project.target_value_network_params, stock.target_value_network_params, PROJECT_CRITIC,
                 STOCK_CRITIC)
    batch = make_batch(-1.0, 1.0)
    for agent in range(N):
        torch.testing.assert_close(stock.value_loss(batch, agent)[0], project.value_loss(batch, agent)[0], **FLOAT)
        torch.testing.assert_close(stock.actor_loss(batch, agent), project.actor_loss(batch, agent), **FLOAT)
    regularized = MADDPGLoss(actor, stock_critic(), actor_regularization=1e-3)
    with pytest.raises(KeyError, match="writes no \\('agents', 'param'\\)"):
        regularized.actor_loss(batch, 0)


# ----------------------------------------------------------------------------- the trainer-facing API
def test_actor_and_critic_params_are_the_whole_stacked_network_for_every_agent() -> None:
    _, stock = matched_losses()
    names = [key for key, value in stock.actor_network_params.items(True, True) if isinstance(value, nn.Parameter)]
    assert len(stock.actor_params(0)) == len(names) == 6  # 3 linear layers, weight and bias, stacked [N, ...]
    assert all(p.shape[0] == N for p in stock.actor_params(0) + stock.critic_params(0))
    assert [id(p) for p in stock.actor_params(0)] == [id(p) for p in stock.actor_params(2)]
    optimizers = MADDPGOptimizers(stock)
    assert optimizers.actor[0] is optimizers.actor[2] and len(optimizers.state_dict()["critic"]) == 1


def test_sgd_steps_of_agent_i_leave_the_other_agents_rows_unchanged() -> None:
    _, stock = matched_losses()
    optimizers = MADDPGOptimizers(stock, optimizer_class=torch.optim.SGD, max_grad_norm=0.5)
    batch = make_batch()
    before = [p.detach().clone() for p in stock.actor_params(0) + stock.critic_params(0)]
    optimizers.step_critic(1, stock.value_loss(batch, 1)[0])
    optimizers.step_actor(1, stock.actor_loss(batch, 1))
    after = stock.actor_params(0) + stock.critic_params(0)
    for old, new in zip(before, after, strict=True):
        assert torch.equal(old[0], new[0]) and torch.equal(old[2], new[2])
    assert all(not torch.equal(old[1], new[1]) for old, new in zip(before, after, strict=True))


def test_clipped_grad_norm_is_the_agents_own_norm() -> None:
    project, stock = matched_losses()
    batch = make_batch()
    batch["next", "agents", "reward"] *= 100.0
    expected = MADDPGOptimizers(project, max_grad_norm=0.01).step_critic(2, project.value_loss(batch, 2)[0])
    actual = MADDPGOptimizers(stock, max_grad_norm=0.01).step_critic(2, stock.value_loss(batch, 2)[0])
    torch.testing.assert_close(actual, expected, **FLOAT)


@pytest.mark.parametrize("updater_class", [SoftUpdate, ForeachSoftUpdate])
def test_soft_update_moves_the_stacked_targets_by_tau(updater_class: type[SoftUpdate]) -> None:
    _, stock = matched_losses()
    updater = updater_class(stock, tau=0.25)
    online = stock.value_network_params.data.clone()
    target = stock.target_value_network_params.data.clone()
    updater.step()
    expected = target.apply(lambda t, o: t + 0.25 * (o - t), online)
    for key, value in expected.items(True, True):
        torch.testing.assert_close(stock.target_value_network_params.get(key), value)


def test_dtype_cast_reaches_the_stock_networks() -> None:
    _, stock = matched_losses()
    stock = stock.double()
    batch = make_batch().apply(lambda t: t.double() if t.is_floating_point() else t)
    value_loss, td = stock.value_loss(batch, 0)
    assert value_loss.dtype == td.dtype == torch.float64
    assert stock.actor_loss(batch, 2).dtype == torch.float64


# ----------------------------------------------------------------------------- errors
def test_the_number_of_agents_is_read_and_checked() -> None:
    with pytest.raises(ValueError, match="disagrees"):
        MADDPGLoss(stock_policy(), stock_critic(), n_agents=N + 1)
    linear_actor = TensorDictModule(nn.Linear(OBS, ACT), in_keys=[OBS_KEY], out_keys=[ACT_KEY])
    linear_critic = TensorDictModule(nn.Linear(N * (OBS + ACT), 1), in_keys=["joint"], out_keys=[VALUE_KEY])
    with pytest.raises(ValueError, match="pass MADDPGLoss\\(..., n_agents=N\\)"):
        MADDPGLoss(linear_actor, linear_critic)
    assert MADDPGLoss(linear_actor, linear_critic, n_agents=N, actor_regularization=0.0).n_agents == N


def test_a_network_that_writes_the_wrong_key_is_named() -> None:
    critic = ValueOperator(stock_critic_net(), in_keys=[OBS_KEY, ACT_KEY], out_keys=[("agents", "q")])
    loss = MADDPGLoss(stock_policy(), critic)
    with pytest.raises(KeyError, match="value_network wrote no \\('agents', 'state_action_value'\\)"):
        loss.value_loss(make_batch(), 0)
    loss.set_keys(state_action_value=("agents", "q"))
    assert torch.isfinite(loss.value_loss(make_batch(), 0)[0])


@pytest.mark.parametrize("kind", ["project", "stock"])
def test_a_deep_copy_runs_on_its_own_parameters(kind: str) -> None:
    project, stock = matched_losses()
    loss = project if kind == "project" else stock
    copied = copy.deepcopy(loss)
    batch = make_batch()
    torch.testing.assert_close(copied.value_loss(batch, 1)[0], loss.value_loss(batch, 1)[0])
    owned = {id(p) for p in copied.parameters()}
    assert all(id(p) in owned for p in copied.actor_params(1) + copied.critic_params(1))
    original = loss.value_loss(batch, 1)[0].detach()
    optimizer = torch.optim.SGD(copied.critic_params(1), lr=0.1)
    copied.value_loss(batch, 1)[0].backward()
    optimizer.step()
    assert copied.value_loss(batch, 1)[0] < original  # the copy's networks see the copy's update
    assert torch.equal(loss.value_loss(batch, 1)[0].detach(), original)  # the original does not
