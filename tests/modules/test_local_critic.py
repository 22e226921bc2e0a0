"""model=local's critic: robot i's value reads its K nearest robots (and the flock's mean), not the whole flock."""
import pytest
import torch
from tensordict import TensorDict

from flock_torchrl.modules import DeepSetsActor, LocalCritic, make_local_critic, make_set_actor
from flock_torchrl.modules.local_critic import nearest_robot_ids
from flock_torchrl.objectives import MADDPGLoss
from torchrl.data import Bounded

K, SLOTS, M = 3, 3, 2
OBS = 6 + 5 * SLOTS + 5 * M


@pytest.fixture()
def critic() -> LocalCritic:
    torch.manual_seed(0)
    return LocalCritic(2, rho_c=0.5, neighbours=K, neighbour_slots=SLOTS)


def test_nearest_robot_ids_are_sorted_by_distance_and_skip_the_robot_itself() -> None:
    torch.manual_seed(1)
    pos = torch.rand(5, 8, 2)
    ids = nearest_robot_ids(pos, slice(None), 3)
    for b in range(5):
        for i in range(8):
            distance = [(float((pos[b, j] - pos[b, i]).norm()), j) for j in range(8) if j != i]
            assert ids[b, i].tolist() == [j for _, j in sorted(distance)[:3]]


def test_one_robots_value_is_its_slice_of_the_whole_pass(critic: LocalCritic) -> None:
    obs, action = torch.randn(6, 7, OBS), torch.randn(6, 7, 2)
    whole = critic(obs, action)
    for agent in range(7):
        torch.testing.assert_close(critic.agent_forward(obs, action, agent), whole[..., agent, :])


def test_permuting_robots_permutes_values(critic: LocalCritic) -> None:
    obs, action = torch.randn(4, 6, OBS), torch.randn(4, 6, 2)
    perm = torch.randperm(6)
    torch.testing.assert_close(critic(obs[:, perm], action[:, perm]), critic(obs, action)[:, perm])


def test_the_action_of_a_robot_beyond_the_k_nearest_changes_no_value_of_robot_i(critic: LocalCritic) -> None:
    torch.manual_seed(2)
    obs, action = torch.randn(1, 8, OBS), torch.randn(1, 8, 2)
    near = set(nearest_robot_ids(obs[..., :2], slice(0, 1), K).flatten().tolist())
    far = next(j for j in range(1, 8) if j not in near)
    nearer = next(iter(near))
    moved_far, moved_near = action.clone(), action.clone()
    moved_far[0, far] += 5.0
    moved_near[0, nearer] += 5.0
    base = critic.agent_forward(obs, action, 0)
    assert torch.equal(critic.agent_forward(obs, moved_far, 0), base)
    assert not torch.allclose(critic.agent_forward(obs, moved_near, 0), base)


def test_a_flock_smaller_than_k_reads_every_other_robot(critic: LocalCritic) -> None:
    obs, action = torch.randn(3, 2, OBS), torch.randn(3, 2, 2)
    assert critic(obs, action).shape == (3, 2, 1)
    assert nearest_robot_ids(obs[..., :2], slice(None), K).shape == (3, 2, 1)


def local_loss(n: int) -> MADDPGLoss:
    torch.manual_seed(0)
    actor = make_set_actor(Bounded(-1.0, 1.0, shape=(n, 2)), rho_c=0.5, neighbour_slots=SLOTS)
    critic = make_local_critic(2, rho_c=0.5, neighbours=K, neighbour_slots=SLOTS)
    return MADDPGLoss(actor, critic, n_agents=n, use_prioritized_weights=False)


def batch(n: int, size: int = 16) -> TensorDict:
    torch.manual_seed(3)
    return TensorDict({
        ("agents", "observation"): torch.randn(size, n, OBS), ("agents", "action"): torch.rand(size, n, 2) * 2 - 1,
        ("next", "agents", "observation"): torch.randn(size, n, OBS),
        ("next", "agents", "reward"): torch.randn(size, n, 1), ("next", "terminated"): torch.zeros(size, 1, dtype=bool),
    }, [size])


@pytest.mark.parametrize("agent", [0, 4])
def test_the_td_target_needs_only_the_k_plus_one_target_actions(agent: int) -> None:
    loss, td = local_loss(7), batch(7)
    assert type(loss._agent_nets).__name__ == "LocalNetworks"
    full = loss.target_next_action(td)
    partial = loss._agent_nets.target_next_action(td, agent)
    rows = (partial != 0).any(-1)
    assert rows.sum(-1).eq(K + 1).all()  # robot `agent` and its K nearest at the next observation
    torch.testing.assert_close(partial[rows], full[rows])
    value_from_partial, _ = loss.value_loss(td, agent=agent)
    value_from_full, _ = loss.value_loss(td, agent=agent, next_action=full)
    torch.testing.assert_close(value_from_partial, value_from_full)


def test_the_losses_reach_the_shared_weights() -> None:
    loss, td = local_loss(5), batch(5)
    out = loss(td)
    (out["loss_value"] + out["loss_actor"]).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in loss.value_network_params.values(True, True))
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in loss.actor_network_params.values(True, True))
    assert isinstance(loss.actor_network.module, DeepSetsActor)
