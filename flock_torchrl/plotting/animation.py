"""Animated GIF of one episode: robots, their communication edges, obstacles (perceived ones highlighted).

Frames are drawn by one update function; :func:`save_episode_gif` plays it through matplotlib's ``FuncAnimation``
and writes the GIF with its ``PillowWriter`` (Pillow comes with matplotlib), :func:`render_episode_frames` hands
the same frames back as arrays.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless

import numpy as np
import torch
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from tensordict import TensorDictBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.plotting.episode_data import EpisodeTrace, episode_trace
from flock_torchrl.plotting.trajectory import draw_arena
from flock_torchrl.envs.perception import perceived_obstacles

__all__ = ["save_episode_gif", "render_episode_frames"]

PERCEIVED_COLOR = "black"
UNSEEN_COLOR = "silver"
FIGSIZE = 4.0  # inches: the 2 m arena in a 320 px square at DPI
DPI = 80  # a 61-frame episode GIF at this size is about 0.2 MB


def _communication_segments(positions: np.ndarray, rho_c: float) -> list[np.ndarray]:
    dist = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu(dist <= rho_c, k=1))
    return [np.stack([positions[a], positions[b]]) for a, b in zip(i, j)]


def _perceived_any(trace: EpisodeTrace, config: FlockingConfig) -> np.ndarray:
    """``[T + 1, M]`` bool: obstacle seen by at least one robot (the env's shared perception)."""
    seen = perceived_obstacles(
        torch.from_numpy(trace.robot_pos), torch.from_numpy(trace.obstacle_pos), config.rho_c, config.rho_p
    )
    return seen.any(-2).numpy()


def _episode_figure(
    trace: EpisodeTrace, config: FlockingConfig, figsize: float, dpi: int, trail: int | None
) -> tuple[Figure, Callable[[int], None]]:
    """The figure of the episode and the function that draws its state ``t`` into it."""
    seen = _perceived_any(trace, config)
    fig = Figure(figsize=(figsize, figsize), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    draw_arena(ax, trace, config)
    colors = matplotlib.colormaps["tab10"]
    obstacle_discs, safety_rings = [], []
    for k in range(trace.n_obstacles):
        center = tuple(trace.obstacle_pos[0, k])
        obstacle_discs.append(ax.add_patch(Circle(center, config.obstacle_radius, color=UNSEEN_COLOR)))
        safety_rings.append(
            ax.add_patch(Circle(center, config.rho_o, fill=False, linestyle="--", linewidth=0.7, edgecolor="gray"))
        )
    edges = ax.add_collection(LineCollection([], colors="tab:blue", linewidths=0.7, alpha=0.7))
    trails, robots = [], []
    for i in range(trace.n_robots):
        (line,) = ax.plot([], [], color=colors(i % 10), linewidth=1.0, alpha=0.6)
        trails.append(line)
        robots.append(ax.add_patch(Circle(tuple(trace.robot_pos[0, i]), config.robot_radius, color=colors(i % 10))))
    title = ax.set_title("")
    fig.tight_layout()

    def draw_state(t: int) -> None:
        start = 0 if trail is None else max(0, t - trail)
        for i in range(trace.n_robots):
            robots[i].set_center(tuple(trace.robot_pos[t, i]))
            trails[i].set_data(trace.robot_pos[start : t + 1, i, 0], trace.robot_pos[start : t + 1, i, 1])
        for k in range(trace.n_obstacles):
            center = tuple(trace.obstacle_pos[t, k])
            obstacle_discs[k].set_center(center)
            obstacle_discs[k].set_color(PERCEIVED_COLOR if seen[t, k] else UNSEEN_COLOR)
            safety_rings[k].set_center(center)
        edges.set_segments(_communication_segments(trace.robot_pos[t], config.rho_c))
        title.set_text(f"step {t}/{trace.num_frames - 1}")

    return fig, draw_state


def render_episode_frames(
    rollout_td: TensorDictBase,
    config: FlockingConfig,
    env_index: int = 0,
    figsize: float = FIGSIZE,
    dpi: int = DPI,
    trail: int | None = None,
) -> list[np.ndarray]:
    """One RGB image ``[H, W, 3]`` (uint8) per state of the episode, the reset state first (``T + 1``).

    Robots are discs of their true radius with a fading trail; communication edges (``‖p_i - p_j‖ ≤ ρ_c``)
    are thin lines; obstacles are discs with their dashed ρ_o circle, black while some robot perceives them
    (shared perception, ρ_p), grey otherwise.

    Args:
        rollout_td: a rollout with batch ``[B, T]`` or ``[T]``.
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig`.
        env_index: which env of the batch.
        figsize: side of the square figure, inches.
        dpi: resolution.
        trail: how many past positions to draw behind each robot (``None``: the whole path so far).

    Examples:
        >>> from flock_torchrl.envs import FlockingEnv
        >>> from flock_torchrl.policies import OlfatiSaberController
        >>> env = FlockingEnv(num_envs=1, scenario="static", seed=0)
        >>> rollout = env.rollout(3, OlfatiSaberController(env.config), break_when_any_done=False)
        >>> frames = render_episode_frames(rollout, env.config, dpi=20)
        >>> len(frames), frames[0].shape
        (4, (80, 80, 3))
    """
    trace = episode_trace(rollout_td, env_index)
    fig, draw_state = _episode_figure(trace, config, figsize, dpi, trail)
    frames = []
    for t in range(trace.num_frames):
        draw_state(t)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    return frames


def save_episode_gif(
    rollout_td: TensorDictBase,
    config: FlockingConfig,
    path: str | os.PathLike,
    env_index: int = 0,
    fps: float = 10.0,
    figsize: float = FIGSIZE,
    dpi: int = DPI,
    trail: int | None = None,
) -> Path:
    """Writes an animated GIF of one episode (``T + 1`` frames, looping forever) and returns its path.

    Args:
        rollout_td: a rollout with batch ``[B, T]`` or ``[T]``.
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig`.
        path: output file (``.gif``); parent folders are created.
        env_index: which env of the batch.
        fps: frames per second (10 plays the episode in real time at ``dt = 0.1``).
        figsize, dpi, trail: as in :func:`render_episode_frames`.

    Examples:
        >>> import tempfile, os
        >>> from flock_torchrl.envs import FlockingEnv
        >>> from flock_torchrl.policies import OlfatiSaberController
        >>> from flock_torchrl.plotting import save_episode_gif
        >>> env = FlockingEnv(num_envs=1, scenario="dynamic", seed=0)
        >>> rollout = env.rollout(10, OlfatiSaberController(env.config), break_when_any_done=False)
        >>> out = save_episode_gif(rollout, env.config, os.path.join(tempfile.mkdtemp(), "episode.gif"))
        >>> out.exists()
        True
    """
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {str(path)!r}")
    trace = episode_trace(rollout_td, env_index)
    fig, draw_state = _episode_figure(trace, config, figsize, dpi, trail)
    path.parent.mkdir(parents=True, exist_ok=True)
    animation = FuncAnimation(fig, draw_state, frames=trace.num_frames, cache_frame_data=False, repeat=False)
    animation.save(path, writer=PillowWriter(fps=fps))  # loops forever, as GIFs of episodes should
    return path
