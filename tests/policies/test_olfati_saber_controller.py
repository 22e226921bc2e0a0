"""The Olfati-Saber controller as a policy: bounds, directions, batching, devices."""
import pytest
import torch
from tensordict import TensorDict

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.policies import OlfatiSaberController


def _state(pos, vel=None, obstacles=None, target=(0.9, 0.9)):
    pos = torch.as_tensor(pos, dtype=torch.float32)
    b = pos.shape[0]
    obstacles = torch.zeros(b, 0, 2) if obstacles is None else torch.as_tensor(obstacles, dtype=torch.float32)
    return TensorDict(
        {
            "state": {
                "robot_pos": pos,
                "robot_vel": torch.zeros_like(pos) if vel is None else torch.as_tensor(vel, dtype=torch.float32),
                "obstacle_pos": obstacles,
                "obstacle_vel": torch.zeros_like(obstacles),
                "target_pos": torch.tensor(target, dtype=torch.float32).expand(b, 2),
            }
        },
        batch_size=[b],
    )


@pytest.fixture
def config():
    return FlockingConfig(scenario="static")


def test_lone_far_robot_pushes_towards_target_at_the_force_limit(config):
    policy = OlfatiSaberController(config)
    td = policy(_state([[[-0.8, -0.8]]]))
    force = td["agents", "action"][0, 0]
    direction = torch.tensor([1.0, 1.0]) / 2**0.5
    assert torch.dot(force, direction) / force.norm() > 0.999
    torch.testing.assert_close(force.norm(), torch.tensor(config.max_force))


def test_output_never_exceeds_the_force_limit(config):
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(64, 5, 2, generator=gen) * 2 - 1
    vel = (torch.rand(64, 5, 2, generator=gen) * 2 - 1) * 2
    obstacles = torch.rand(64, 5, 2, generator=gen) * 2 - 1
    policy = OlfatiSaberController(config)
    force = policy(_state(pos, vel, obstacles))["agents", "action"]
    assert force.shape == (64, 5, 2)
    assert torch.isfinite(force).all()
    assert force.norm(dim=-1).max() <= config.max_force * (1 + 1e-6)


def test_close_obstacle_repels(config):
    # robot at rest, target straight behind it (-x), obstacle 0.12 away in +y: the force has a -y component
    policy = OlfatiSaberController(config, c1_gamma=0.0, c2_gamma=0.0, lookahead=0.0)
    td = policy(_state([[[0.0, 0.0]]], obstacles=[[[0.0, 0.12]]], target=(-0.5, 0.0)))
    force = td["agents", "action"][0, 0]
    assert force[1] < -0.5
    assert force[0].abs() < 1e-6


def test_robot_inside_the_obstacle_disc_is_pushed_out(config):
    policy = OlfatiSaberController(config, c1_gamma=0.0, c2_gamma=0.0, lookahead=0.0)
    force = policy(_state([[[0.0, 0.0]]], obstacles=[[[0.03, 0.0]]]))["agents", "action"][0, 0]
    assert force[0] < 0  # away from the obstacle centre at +x


def test_unperceived_obstacle_is_ignored(config):
    # obstacle behind a robot at 0.13 from it would repel; with perception off-range (rho_p tiny) it must not
    narrow = config.replace(rho_p=0.12, rho_o=0.05)
    policy = OlfatiSaberController(narrow, c1_gamma=0.0, c2_gamma=0.0, lookahead=0.0)
    force = policy(_state([[[0.0, 0.0]]], obstacles=[[[0.0, 0.13]]]))["agents", "action"][0, 0]
    torch.testing.assert_close(force, torch.zeros(2))
    seeing = OlfatiSaberController(narrow, c1_gamma=0.0, c2_gamma=0.0, lookahead=0.0, use_perception=False)
    assert seeing(_state([[[0.0, 0.0]]], obstacles=[[[0.0, 0.13]]]))["agents", "action"][0, 0, 1] < 0


def test_alpha_term_repels_close_and_attracts_at_range(config):
    policy = OlfatiSaberController(config, c1_gamma=0.0, c2_gamma=0.0, lookahead=0.0)
    close = policy(_state([[[0.0, 0.0], [0.08, 0.0]]]))["agents", "action"][0]
    assert close[0, 0] < 0 and close[1, 0] > 0  # pushed apart
    torch.testing.assert_close(close[0], -close[1])  # action = reaction
    apart = policy(_state([[[0.0, 0.0], [0.17, 0.0]]]))["agents", "action"][0]
    assert apart[0, 0] > 0 and apart[1, 0] < 0  # pulled together (d < 0.17 < r = 0.18)
    at_spacing = policy(_state([[[0.0, 0.0], [0.15, 0.0]]]))["agents", "action"][0]
    torch.testing.assert_close(at_spacing, torch.zeros(2, 2), atol=1e-5, rtol=0)


def test_batch_rows_are_independent(config):
    gen = torch.Generator().manual_seed(1)
    pos = torch.rand(8, 3, 2, generator=gen) - 0.5
    obstacles = torch.rand(8, 5, 2, generator=gen) - 0.5
    policy = OlfatiSaberController(config)
    batched = policy(_state(pos, obstacles=obstacles))["agents", "action"]
    single = policy(_state(pos[3:4], obstacles=obstacles[3:4]))["agents", "action"]
    torch.testing.assert_close(batched[3:4], single)


def test_extra_leading_dims_work(config):
    policy = OlfatiSaberController(config)
    pos = torch.zeros(2, 4, 3, 2) + torch.tensor([[0.0, 0.0], [0.15, 0.0], [0.0, 0.15]])
    force = policy.control(pos, torch.zeros_like(pos), torch.zeros(2, 4, 0, 2), torch.ones(2, 4, 2) * 0.9)
    assert force.shape == (2, 4, 3, 2)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_runs_on_cuda(config):
    policy = OlfatiSaberController(config)
    td = _state([[[-0.8, -0.8], [-0.7, -0.8]]], obstacles=[[[0.0, 0.0]]]).to("cuda")
    assert policy(td)["agents", "action"].device.type == "cuda"


@pytest.mark.parametrize(
    "kwargs, match",
    [({"spacing": 0.05}, "spacing"), ({"range_ratio": 0.9}, "range_ratio"), ({"c1_gamma": -1.0}, "c1_gamma"),
     ({"lookahead": float("nan")}, "lookahead")],
)
def test_bad_arguments_raise(config, kwargs, match):
    with pytest.raises(ValueError, match=match):
        OlfatiSaberController(config, **kwargs)


def test_config_type_checked():
    with pytest.raises(TypeError, match="FlockingConfig"):
        OlfatiSaberController({"rho_c": 0.2})


def test_module_keys(config):
    policy = OlfatiSaberController(config)
    assert ("state", "robot_pos") in policy.in_keys
    assert policy.out_keys == [("agents", "action")]
