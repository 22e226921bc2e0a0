"""Trajectory figures and episode GIFs on a small synthetic rollout."""
import numpy as np
import pytest
import torch
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from PIL import Image, ImageSequence
from tensordict import TensorDict

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.plotting import episode_trace, plot_trajectories, render_episode_frames, save_episode_gif


def _rollout(b=2, t=6, n=4, m=2, moving=False):
    gen = torch.Generator().manual_seed(0)
    start = torch.rand(b, n, 2, generator=gen) - 0.5
    steps = torch.cumsum(torch.full((b, t, n, 2), 0.02), dim=1)
    robots = start.unsqueeze(1) + steps  # [B, T, N, 2] after each step
    obstacles = (torch.rand(b, 1, m, 2, generator=gen) - 0.5).expand(b, t, m, 2).clone()
    if moving:
        obstacles = obstacles + torch.cumsum(torch.full((b, t, m, 2), -0.03), dim=1)
    before_robots = torch.cat([start.unsqueeze(1), robots[:, :-1]], dim=1)
    before_obstacles = torch.cat([obstacles[:, :1], obstacles[:, :-1]], dim=1)
    target = torch.full((b, t, 2), 0.9)
    state = lambda r, o: {"robot_pos": r, "obstacle_pos": o, "target_pos": target}
    return TensorDict(
        {"state": state(before_robots, before_obstacles), "next": {"state": state(robots, obstacles)}}, batch_size=[b, t]
    )


CONFIG = FlockingConfig(scenario="dynamic")


def test_trace_prepends_the_reset_state():
    td = _rollout()
    trace = episode_trace(td, env_index=1)
    assert trace.robot_pos.shape == (7, 4, 2)
    np.testing.assert_allclose(trace.robot_pos[0], td["state", "robot_pos"][1, 0].numpy())
    np.testing.assert_allclose(trace.robot_pos[-1], td["next", "state", "robot_pos"][1, -1].numpy())
    with pytest.raises(ValueError, match="env_index"):
        episode_trace(td, env_index=2)


@pytest.mark.parametrize("moving", [False, True])
def test_trajectory_figure_has_one_path_per_robot(moving):
    fig = plot_trajectories(_rollout(moving=moving), CONFIG, env_index=0)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert sum(line.get_gid() == "robot_path" for line in ax.lines) == 4
    assert sum(line.get_gid() == "obstacle_path" for line in ax.lines) == (2 if moving else 0)
    radii = sorted(round(p.radius, 3) for p in ax.patches if isinstance(p, Circle))
    # per obstacle: a disc and the ρ_o circle (plus the start disc when moving); the target disk and ρ_g circle
    assert radii.count(CONFIG.rho_o) >= 2 and CONFIG.rho_g in radii and CONFIG.target_draw_radius in radii
    assert ax.get_aspect() == 1.0
    labels = ax.get_legend_handles_labels()[1]
    assert "robot 0" in labels and "target" in labels


def test_trajectory_into_given_axes():
    fig = Figure()
    ax = fig.add_subplot(1, 2, 2)
    assert plot_trajectories(_rollout(), CONFIG, ax=ax) is fig


def test_gif_has_one_frame_per_state(tmp_path):
    path = save_episode_gif(_rollout(t=5), CONFIG, tmp_path / "sub" / "episode.gif", env_index=1, fps=5, dpi=40)
    assert path.exists()
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == 6
        assert gif.size == (160, 160)  # 4 in at 40 dpi
        assert gif.info["loop"] == 0  # loops forever
        assert [frame.info["duration"] for frame in ImageSequence.Iterator(gif)] == [200] * 6  # 5 fps


def test_gif_frames_are_the_rendered_frames(tmp_path):
    rollout = _rollout(t=3)
    path = save_episode_gif(rollout, CONFIG, tmp_path / "episode.gif", env_index=0, dpi=30)
    rendered = render_episode_frames(rollout, CONFIG, env_index=0, dpi=30)
    with Image.open(path) as gif:
        written = [np.asarray(frame.convert("RGB"), dtype=np.int16) for frame in ImageSequence.Iterator(gif)]
    assert len(written) == len(rendered) == 4 and written[0].shape == rendered[0].shape
    # frame t of the GIF is rendered state t (up to the GIF's 256-colour palette), no other state
    gaps = np.array([[np.abs(image - frame).mean() for frame in rendered] for image in written])
    assert (gaps.argmin(1) == np.arange(4)).all() and gaps.diagonal().max() < 0.25


def test_gif_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="gif"):
        save_episode_gif(_rollout(), CONFIG, tmp_path / "episode.mp4")
    with pytest.raises(ValueError, match="fps"):
        save_episode_gif(_rollout(), CONFIG, tmp_path / "episode.gif", fps=0)
