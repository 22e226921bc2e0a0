"""FlockingEnv.render and draw_frame: VmasEnv's signature, headless uint8 frames that show the arena state."""
import numpy as np
import pytest
import torch

from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.envs.render import FrameStyle, draw_frame

STYLE = FrameStyle()


def pixel_of(point, width, height, config=FlockingConfig(), style=STYLE, center=(0.0, 0.0)):
    """(row, col) of a world point, computed here from the view's definition: the arena plus margin fills
    the shorter side, centred on ``center``, y pointing up."""
    scale = min(width, height) / (2 * (config.arena_half_size + style.margin))
    col = width / 2 + (point[0] - center[0]) * scale
    row = height / 2 - (point[1] - center[1]) * scale
    return int(row), int(col)


def test_default_frame_is_a_square_uint8_rgb_image():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0)
    env.reset()
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (STYLE.height, STYLE.width, 3) and frame.dtype == np.uint8


def test_frame_size_is_set_by_keywords():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    env.reset()
    assert env.render(mode="rgb_array", env_index=1, agent_index_focus=None, width=120, height=90).shape == (90, 120, 3)


def test_robots_obstacles_and_target_are_drawn_where_they_are():
    env = FlockingEnv(num_envs=1, scenario="static", seed=0, n_robots=2, n_obstacles=1)
    env.reset()
    env.set_state(
        robot_pos=torch.tensor([[[-0.5, -0.5], [0.5, -0.5]]]),
        obstacle_pos=torch.tensor([[[0.0, 0.4]]]),
        target_pos=torch.tensor([[0.9, 0.9]]),
    )
    frame = env.render(width=200, height=200)
    assert tuple(frame[pixel_of((-0.5, -0.5), 200, 200)]) == STYLE.robots[0]
    assert tuple(frame[pixel_of((0.5, -0.5), 200, 200)]) == STYLE.robots[1]
    assert tuple(frame[pixel_of((0.0, 0.4), 200, 200)]) == STYLE.obstacle
    assert tuple(frame[pixel_of((0.9, 0.9), 200, 200)]) == STYLE.target
    assert tuple(frame[pixel_of((0.0, -0.2), 200, 200)]) == STYLE.background


def test_a_link_joins_robots_within_rho_c_and_only_them():
    config = FlockingConfig(scenario="free", n_robots=2)
    midpoint = (0.0, 0.0)
    near = draw_frame(np.array([[-0.08, 0.0], [0.08, 0.0]]), np.zeros((0, 2)), np.array([0.9, 0.9]), config, 400, 400)
    far = draw_frame(np.array([[-0.15, 0.0], [0.15, 0.0]]), np.zeros((0, 2)), np.array([0.9, 0.9]), config, 400, 400)
    row, col = pixel_of(midpoint, 400, 400)
    assert tuple(near[row, col]) == STYLE.link  # 0.16 <= rho_c = 0.2
    assert tuple(far[row, col]) == STYLE.background  # 0.30 > rho_c


def test_agent_focus_centres_the_view_on_that_robot():
    env = FlockingEnv(num_envs=1, scenario="free", seed=0, n_robots=2)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[-0.7, 0.6], [0.3, -0.2]]]))
    frame = env.render(agent_index_focus=1, width=160, height=120)
    assert tuple(frame[60, 80]) == STYLE.robots[1]
    assert tuple(frame[pixel_of((-0.7, 0.6), 160, 120, center=(0.3, -0.2))]) == STYLE.robots[0]


def test_render_follows_the_state_of_the_chosen_env():
    env = FlockingEnv(num_envs=2, scenario="free", seed=0, n_robots=1)
    env.reset()
    env.set_state(robot_pos=torch.tensor([[[-0.5, 0.0]], [[0.5, 0.0]]]))
    assert tuple(env.render(env_index=1)[pixel_of((0.5, 0.0), STYLE.width, STYLE.height)]) == STYLE.robots[0]
    assert tuple(env.render(env_index=0)[pixel_of((0.5, 0.0), STYLE.width, STYLE.height)]) == STYLE.background


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mode": "human"}, "unsupported render mode 'human'"),
        ({"env_index": 2}, "env_index 2 out of range"),
        ({"agent_index_focus": 3}, "agent_index_focus 3 out of range"),
        ({"width": 0}, "frame width must be an int >= 1, got 0"),
    ],
)
def test_bad_render_arguments_name_the_value(kwargs, match):
    env = FlockingEnv(num_envs=2, scenario="free", seed=0)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.render(**kwargs)


def test_render_before_reset_raises():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before render\(\)"):
        FlockingEnv(num_envs=1, scenario="free", seed=0).render()
