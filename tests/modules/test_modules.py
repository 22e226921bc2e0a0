"""Per-agent MLPs, bounded actors, centralized critics and annealed exploration noise."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from flock_torchrl.modules import (
    AnnealedGaussianNoise,
    CentralizedCritic,
    PerAgentMLP,
    TanhBoundedActor,
    bounds_from_spec,
    make_maddpg_actor,
    make_maddpg_critic,
)
from flock_torchrl.modules.mlp import _plain_functional_forward

N, OBS, ACT = 3, 5, 2


def _obs_td(batch: int = 7, scale: float = 1.0) -> TensorDict:
    return TensorDict({("agents", "observation"): torch.randn(batch, N, OBS) * scale}, [batch])


# ----------------------------------------------------------------------------- PerAgentMLP
def test_per_agent_mlp_layout_is_two_hidden_layers_and_a_linear_output() -> None:
    mlp = PerAgentMLP(OBS, ACT, N, centralized=False, depth=2, num_cells=64)
    assert len(mlp.agent_networks) == N
    linears = [layer for layer in mlp.network(0) if isinstance(layer, nn.Linear)]
    assert [(layer.in_features, layer.out_features) for layer in linears] == [(OBS, 64), (64, 64), (64, ACT)]
    assert isinstance(mlp.network(0)[-1], nn.Linear)  # linear output, no activation
    assert mlp(torch.randn(4, 6, N, OBS)).shape == (4, 6, N, ACT)


def test_decentralized_agent_output_depends_only_on_its_own_input() -> None:
    mlp = PerAgentMLP(OBS, ACT, N, centralized=False)
    x = torch.randn(8, N, OBS)
    y = mlp(x)
    x2 = x.clone()
    x2[:, 1] += 10.0
    y2 = mlp(x2)
    torch.testing.assert_close(y2[:, 0], y[:, 0])
    torch.testing.assert_close(y2[:, 2], y[:, 2])
    assert not torch.allclose(y2[:, 1], y[:, 1])


def test_centralized_agent_output_depends_on_every_agent() -> None:
    mlp = PerAgentMLP(OBS, 1, N, centralized=True)
    x = torch.randn(8, N, OBS)
    y = mlp(x)
    x2 = x.clone()
    x2[:, 2] += 10.0
    assert not torch.allclose(mlp(x2)[:, 0], y[:, 0])
    assert mlp.network(0)[0].in_features == N * OBS


def test_agents_have_distinct_parameters_unless_shared() -> None:
    mlp = PerAgentMLP(OBS, ACT, N, centralized=False)
    ids = [{id(p) for p in mlp.agent_parameters(i)} for i in range(N)]
    assert all(ids[i].isdisjoint(ids[j]) for i in range(N) for j in range(N) if i != j)
    shared = PerAgentMLP(OBS, ACT, N, centralized=False, share_params=True)
    assert len(shared.agent_networks) == 1
    assert [id(p) for p in shared.agent_parameters(0)] == [id(p) for p in shared.agent_parameters(2)]
    x = torch.randn(4, 1, OBS).expand(4, N, OBS)
    y = shared(x)
    torch.testing.assert_close(y[:, 0], y[:, 2])


def test_shared_centralized_mlp_tells_agents_apart_with_agent_id() -> None:
    mlp = PerAgentMLP(OBS, 1, N, centralized=True, share_params=True)
    assert mlp.agent_id
    assert mlp.network(0)[0].in_features == N * OBS + N
    y = mlp(torch.randn(4, N, OBS))
    assert not torch.allclose(y[:, 0], y[:, 1])
    no_id = PerAgentMLP(OBS, 1, N, centralized=True, share_params=True, agent_id=False)
    y = no_id(torch.randn(4, N, OBS))
    torch.testing.assert_close(y[:, 0], y[:, 1])


def test_agent_forward_with_params_matches_functional_call() -> None:
    mlp = PerAgentMLP(OBS, ACT, N, centralized=False)
    other = [torch.randn_like(p) for p in mlp.agent_parameters(1)]
    x = torch.randn(9, OBS)
    names = [name for name, _ in mlp.network(1).named_parameters()]
    expected = torch.func.functional_call(mlp.network(1), dict(zip(names, other, strict=True)), (x,))
    torch.testing.assert_close(mlp.agent_forward(x, 1, other), expected)
    torch.testing.assert_close(_plain_functional_forward(mlp.network(1), x, other), expected)
    # the module's own parameters are untouched
    assert not torch.equal(mlp.agent_forward(x, 1), expected)


def test_per_agent_mlp_rejects_bad_input() -> None:
    mlp = PerAgentMLP(OBS, ACT, N, centralized=False)
    with pytest.raises(ValueError, match="expected inputs of shape"):
        mlp(torch.randn(4, N + 1, OBS))
    with pytest.raises(ValueError, match="agent must be in"):
        mlp.network(N)
    with pytest.raises(ValueError, match="num_cells"):
        PerAgentMLP(OBS, ACT, N, centralized=False, num_cells=0)


# ----------------------------------------------------------------------------- actors
@pytest.mark.parametrize(("low", "high"), [(-2.0, 2.0), (-0.5, 3.0)])
def test_actor_actions_stay_within_the_spec(low: float, high: float) -> None:
    spec = Bounded(low, high, shape=(N, ACT))
    actor = make_maddpg_actor(spec, OBS)
    td = actor(_obs_td(batch=256, scale=1e4))  # saturate tanh
    action = td["agents", "action"]
    assert action.shape == (256, N, ACT)
    assert spec.is_in(action)
    assert action.min() >= low and action.max() <= high
    # saturation reaches the bounds
    assert torch.isclose(action.max(), torch.tensor(high)) or torch.isclose(action.min(), torch.tensor(low))


def test_actor_is_scaled_tanh_of_the_mlp_output() -> None:
    actor = make_maddpg_actor(Bounded(-2.0, 2.0, shape=(N, ACT)), OBS)
    obs = torch.randn(4, N, OBS)
    param = actor.module.mlp(obs)
    torch.testing.assert_close(actor.module(obs), 2.0 * torch.tanh(param))
    action_1, param_1 = actor.module.agent_forward(obs[:, 1], 1)
    torch.testing.assert_close(param_1, param[:, 1])
    torch.testing.assert_close(action_1, 2.0 * torch.tanh(param[:, 1]))


def test_bounds_from_batched_and_composite_specs() -> None:
    leaf = Bounded(-torch.ones(16, N, ACT), torch.ones(16, N, ACT), shape=(16, N, ACT))
    low, high = bounds_from_spec(leaf)
    assert low.shape == (N, ACT) and torch.all(low == -1) and torch.all(high == 1)
    composite = Composite({("agents", "action"): Bounded(-3.0, 3.0, shape=(N, ACT))})
    low, high = bounds_from_spec(composite, ("agents", "action"))
    assert torch.all(high == 3)
    actor = make_maddpg_actor(composite, OBS)
    assert actor.module.n_agents == N
    with pytest.raises(TypeError, match="bounded"):
        bounds_from_spec(Unbounded(shape=(N, ACT)))
    high = torch.stack([torch.ones(N, ACT), 2 * torch.ones(N, ACT)])
    uneven = Bounded(-torch.ones(2, N, ACT), high, shape=(2, N, ACT))
    with pytest.raises(ValueError, match="differ across"):
        bounds_from_spec(uneven)


def test_actor_rejects_centralized_mlp_and_bad_bounds() -> None:
    with pytest.raises(ValueError, match="centralized"):
        TanhBoundedActor(PerAgentMLP(OBS, ACT, N, centralized=True), -torch.ones(N, ACT), torch.ones(N, ACT))
    with pytest.raises(ValueError, match="exceed"):
        TanhBoundedActor(PerAgentMLP(OBS, ACT, N, centralized=False), torch.ones(N, ACT), torch.ones(N, ACT))


def test_actor_parameter_sharing_option() -> None:
    actor = make_maddpg_actor(Bounded(-1.0, 1.0, shape=(N, ACT)), OBS, share_params=True)
    assert len(actor.module.mlp.agent_networks) == 1
    obs = torch.randn(4, 1, OBS).expand(4, N, OBS)
    action = actor.module(obs)
    torch.testing.assert_close(action[:, 0], action[:, 1])


# ----------------------------------------------------------------------------- critics
def test_critic_values_per_agent_from_the_joint_input() -> None:
    critic = make_maddpg_critic(N, OBS, ACT)
    obs, act = torch.randn(6, N, OBS), torch.randn(6, N, ACT)
    td = critic(TensorDict({("agents", "observation"): obs, ("agents", "action"): act}, [6]))
    value = td["agents", "state_action_value"]
    assert value.shape == (6, N, 1)
    joint = CentralizedCritic.joint_input(obs, act)
    assert joint.shape == (6, N * (OBS + ACT))
    torch.testing.assert_close(joint[:, OBS + ACT : OBS + ACT + OBS], obs[:, 1])  # [o_1, a_1, o_2, a_2, ...]
    for agent in range(N):
        torch.testing.assert_close(value[:, agent], critic.module.agent_forward(joint, agent))
    # changing another agent's action changes the value: the critic is centralized
    act2 = act.clone()
    act2[:, 2] += 1.0
    assert not torch.allclose(critic.module(obs, act2)[:, 0], value[:, 0])


def test_critic_validation() -> None:
    with pytest.raises(ValueError, match="centralized"):
        CentralizedCritic(PerAgentMLP(OBS + ACT, 1, N, centralized=False), OBS)
    with pytest.raises(ValueError, match="observation_dim"):
        CentralizedCritic(PerAgentMLP(OBS + ACT, 1, N, centralized=True), OBS + ACT)


# ----------------------------------------------------------------------------- exploration
def _noise(**kwargs: float | int | tuple) -> AnnealedGaussianNoise:
    defaults = dict(sigma_init=1.0, sigma_end=0.1, annealing_num_steps=1000, action_key=("agents", "action"))
    defaults.update(kwargs)
    return AnnealedGaussianNoise(Bounded(-1.0, 1.0, shape=(N, ACT)), **defaults)


def test_noise_anneals_linearly_and_exactly() -> None:
    noise = _noise()
    assert float(noise.sigma) == pytest.approx(1.0)
    noise.step(250)
    assert float(noise.sigma) == pytest.approx(0.775, abs=1e-7)
    for _ in range(250):
        noise.step()
    assert float(noise.sigma) == pytest.approx(0.55, abs=1e-7)
    noise.step(10_000)
    assert float(noise.sigma) == pytest.approx(0.1, abs=1e-7)
    assert int(noise.step_count) == 10_500


def test_noise_schedule_has_no_float32_drift_over_millions_of_frames() -> None:
    noise = _noise(annealing_num_steps=3_600_000)
    for _ in range(1800):
        noise.step(1000)  # half the schedule
    assert float(noise.sigma) == pytest.approx(0.55, abs=1e-6)


def test_noise_is_added_clamped_and_only_when_exploring() -> None:
    noise = _noise(sigma_init=50.0, sigma_end=50.0)
    td = TensorDict({("agents", "action"): torch.zeros(512, N, ACT)}, [512])
    out = noise(td.clone())["agents", "action"]
    assert out.min() >= -1.0 and out.max() <= 1.0
    assert (out.abs() == 1.0).float().mean() > 0.9  # sigma 50: almost everything clamped
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(noise(td.clone())["agents", "action"], td["agents", "action"])


def test_noise_scale_matches_sigma() -> None:
    noise = _noise(sigma_init=0.2, sigma_end=0.2)
    out = noise(TensorDict({("agents", "action"): torch.zeros(20_000, N, ACT)}, [20_000]))["agents", "action"]
    assert out.std().item() == pytest.approx(0.2, rel=0.03)


def test_noise_state_dict_resumes_the_schedule() -> None:
    noise = _noise()
    noise.step(400)
    fresh = _noise()
    fresh.load_state_dict(noise.state_dict())
    assert int(fresh.step_count) == 400
    assert float(fresh.sigma) == float(noise.sigma)
    fresh.step(100)
    noise.step(100)
    assert float(fresh.sigma) == float(noise.sigma) == pytest.approx(1.0 - 0.9 * 0.5, abs=1e-7)


def test_noise_is_deterministic_with_seed() -> None:
    noise = _noise(sigma_init=0.3, sigma_end=0.3)
    td = TensorDict({("agents", "action"): torch.zeros(8, N, ACT)}, [8])
    torch.manual_seed(3)
    first = noise(td.clone())["agents", "action"]
    torch.manual_seed(3)
    second = noise(td.clone())["agents", "action"]
    assert torch.equal(first, second)


def test_noise_validation() -> None:
    with pytest.raises(ValueError, match="must not exceed"):
        _noise(sigma_init=0.1, sigma_end=0.5)
    with pytest.raises(ValueError, match="annealing_num_steps"):
        _noise(annealing_num_steps=0)
    with pytest.raises(ValueError, match="frames"):
        _noise().step(-1)


def test_actor_with_noise_composes_as_a_policy() -> None:
    from tensordict.nn import TensorDictSequential

    spec = Bounded(-1.0, 1.0, shape=(N, ACT))
    policy = TensorDictSequential(make_maddpg_actor(spec, OBS), _noise(sigma_init=5.0, sigma_end=5.0))
    action = policy(_obs_td(batch=64))["agents", "action"]
    assert spec.is_in(action)
