"""Animated GIF of one episode: robots, their communication edges, obstacles (perceived ones highlighted)."""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless

import imageio.v3 as iio
import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from tensordict import TensorDictBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.plotting.episode_data import EpisodeTrace, episode_trace
from flock_torchrl.plotting.trajectory import draw_arena
from flock_torchrl.policies.olfati_saber import perceived_obstacles

__all__ = ["save_episode_gif", "render_episode_frames"]

PERCEIVED_COLOR = "black"
UNSEEN_COLOR = "silver"


def _communication_segments(positions: np.ndarray, rho_c: float) -> list[np.ndarray]:
    dist = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu(dist <= rho_c, k=1))
    return [np.stack([positions[a], positions[b]]) for a, b in zip(i, j)]


def _perceived_any(trace: EpisodeTrace, config: FlockingConfig) -> np.ndarray:
    """``[T + 1, M]`` bool: obstacle seen by at least one robot (shared perception)."""
    if trace.n_obstacles == 0:
        return np.zeros((trace.num_frames, 0), dtype=bool)
    seen = perceived_obstacles(
        torch.from_numpy(trace.robot_pos), torch.from_numpy(trace.obstacle_pos), config.rho_c, config.rho_p
    )
    return seen.any(-2).numpy()


def render_episode_frames(
    rollout_td: TensorDictBase,
    config: FlockingConfig,
    env_index: int = 0,
    figsize: float = 4.0,
    dpi: int = 80,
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
    """
    trace = episode_trace(rollout_td, env_index)
    seen = _perceived_any(trace, config)
    fig = Figure(figsize=(figsize, figsize), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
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

    frames = []
    for t in range(trace.num_frames):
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
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return frames


def save_episode_gif(
    rollout_td: TensorDictBase,
    config: FlockingConfig,
    path: str | os.PathLike,
    env_index: int = 0,
    fps: float = 10.0,
    **render_kwargs,
) -> Path:
    """Writes an animated GIF of one episode (``T + 1`` frames, looping) and returns its path.

    Args:
        rollout_td: a rollout with batch ``[B, T]`` or ``[T]``.
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig`.
        path: output file (``.gif``); parent folders are created.
        env_index: which env of the batch.
        fps: frames per second (10 plays the episode in real time at ``dt = 0.1``).
        **render_kwargs: forwarded to :func:`render_episode_frames` (``figsize``, ``dpi``, ``trail``).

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
    frames = render_episode_frames(rollout_td, config, env_index, **render_kwargs)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path
