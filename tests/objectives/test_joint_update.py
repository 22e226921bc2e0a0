"""update_mode=joint: one step of the shared networks on all robots' rows is the mean of the per-robot losses."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from flock_torchrl.config import MADDPGConfig
from flock_torchrl.modules import make_local_critic, make_set_actor, make_set_critic
from flock_torchrl.objectives import JointSharedUpdate, MADDPGLoss, MADDPGOptimizers

N, B, SLOTS = 5, 32, 3


def make(critic_kind: str) -> tuple[MADDPGLoss, int]:
    torch.manual_seed(0)
    slots = SLOTS if critic_kind == "local" else None
    actor = make_set_actor(Bounded(-1.0, 1.0, shape=(N, 2)), rho_c=0.6, neighbour_slots=slots)
    if critic_kind == "local":
        critic = make_local_critic(2, rho_c=0.6, neighbours=SLOTS, neighbour_slots=SLOTS)
        obs_dim = 6 + 5 * SLOTS + 5 * 2
    else:
        critic = make_set_critic(2, rho_c=0.6)
        obs_dim = 6 + 4 * (N - 1) + 5 * 2
    return MADDPGLoss(actor, critic, n_agents=N, actor_regularization=0.01), obs_dim


def batch(obs_dim: int) -> TensorDict:
    torch.manual_seed(1)
    return TensorDict({
        ("agents", "observation"): torch.randn(B, N, obs_dim), ("agents", "action"): torch.rand(B, N, 2) * 2 - 1,
        ("next", "agents", "observation"): torch.randn(B, N, obs_dim),
        ("next", "agents", "reward"): torch.randn(B, N, 1),
        ("next", "terminated"): torch.rand(B, 1) < 0.2, "priority_weight": torch.rand(B) + 0.5,
    }, [B])


@pytest.mark.parametrize("critic_kind", ["local", "pooled"])
def test_the_joint_losses_are_the_per_robot_losses(critic_kind: str) -> None:
    loss, obs_dim = make(critic_kind)
    td = batch(obs_dim)
    update = JointSharedUpdate(loss, MADDPGOptimizers(loss))
    value, target = update._values_and_targets(td)
    weight = td["priority_weight"].unsqueeze(-1)
    joint_value = (weight * (value - target).squeeze(-1).square()).mean(0)
    joint_actor = update._actor_losses(td)
    for agent in range(N):
        value_loss, abs_td = loss.value_loss(td, agent=agent)
        torch.testing.assert_close(joint_value[agent], value_loss)
        torch.testing.assert_close((value - target).squeeze(-1).abs()[:, agent].detach(), abs_td)
        torch.testing.assert_close(joint_actor[agent], loss.actor_loss(td, agent=agent))


def test_one_joint_step_moves_the_critic_by_the_mean_per_robot_gradient() -> None:
    loss, obs_dim = make("local")
    td = batch(obs_dim)
    params = list(loss.value_network_params.values(True, True))
    per_robot = [torch.autograd.grad(loss.value_loss(td, agent=i)[0], params) for i in range(N)]
    mean_grad = [torch.stack(g).mean(0) for g in zip(*per_robot)]
    optimizers = MADDPGOptimizers(loss, max_grad_norm=None, optimizer_class=torch.optim.SGD)
    before = [p.detach().clone() for p in params]
    result = JointSharedUpdate(loss, optimizers).step(td)
    lr = optimizers.base_lr["critic"]
    for p, p0, g in zip(params, before, mean_grad):
        torch.testing.assert_close(p.detach(), p0 - lr * g)
    assert result.priority.shape == (B,) and torch.equal(result.priority, result.abs_td_error.mean(-1))


def test_joint_needs_shared_set_networks() -> None:
    from flock_torchrl.modules import make_maddpg_actor, make_maddpg_critic
    loss = MADDPGLoss(make_maddpg_actor(Bounded(-1.0, 1.0, shape=(2, 2)), 4), make_maddpg_critic(2, 4, 2))
    with pytest.raises(TypeError, match="model=deepsets or model=local"):
        JointSharedUpdate(loss, MADDPGOptimizers(loss))


@pytest.mark.parametrize("changes, message", [
    ({"update_mode": "joint", "parameter_sharing": False, "sample_per_agent": False}, "needs parameter_sharing=true"),
    ({"update_mode": "joint", "parameter_sharing": True, "sample_per_agent": True}, "set sample_per_agent=false"),
])
def test_joint_settings_that_contradict_fail_in_one_line(changes, message) -> None:
    with pytest.raises(ValueError, match=message):
        MADDPGConfig(**changes).validate()
