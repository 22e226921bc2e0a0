"""Static trajectory figure of one episode, in the style of the paper's Fig. 10."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: figures are saved or logged, never shown

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from tensordict import TensorDictBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.plotting.episode_data import EpisodeTrace, episode_trace

__all__ = ["plot_trajectories", "draw_arena", "ROBOT_PATH_GID"]

ROBOT_PATH_GID = "robot_path"
OBSTACLE_PATH_GID = "obstacle_path"


def draw_arena(ax: Axes, trace: EpisodeTrace, config: FlockingConfig, margin: float = 0.05) -> None:
    """The arena square, the target disk and its success circle ρ_g, equal aspect and limits."""
    half = config.arena_half_size
    ax.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, fill=False, edgecolor="black", linewidth=1.0))
    gx, gy = trace.target_pos
    ax.add_patch(Circle((gx, gy), config.target_draw_radius, color="tab:green", alpha=0.35, label="target"))
    ax.add_patch(
        Circle((gx, gy), config.goal_radius, fill=False, edgecolor="tab:green", linestyle=":", linewidth=1.0,
               label=r"success radius $\rho_g$")
    )
    ax.set_xlim(-half - margin, half + margin)
    ax.set_ylim(-half - margin, half + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_obstacles(ax: Axes, trace: EpisodeTrace, config: FlockingConfig) -> None:
    moving = trace.num_frames > 1 and bool((abs(trace.obstacle_pos[-1] - trace.obstacle_pos[0]) > 1e-9).any())
    for k in range(trace.n_obstacles):
        path = trace.obstacle_pos[:, k]
        first = k == 0
        if moving:
            ax.plot(path[:, 0], path[:, 1], color="dimgray", linewidth=0.8, alpha=0.6, gid=OBSTACLE_PATH_GID,
                    label="obstacle path" if first else None)
            ax.add_patch(Circle(tuple(path[0]), config.obstacle_radius, color="gray", alpha=0.25))
        x, y = path[-1]
        ax.add_patch(Circle((x, y), config.obstacle_radius, color="dimgray", label="obstacle" if first else None))
        ax.add_patch(
            Circle((x, y), config.rho_o, fill=False, edgecolor="dimgray", linestyle="--", linewidth=0.8,
                   label=r"safety radius $\rho_o$" if first else None)
        )


def plot_trajectories(
    rollout_td: TensorDictBase,
    config: FlockingConfig,
    env_index: int = 0,
    ax: Axes | None = None,
    title: str | None = None,
) -> Figure:
    """Paths of the robots of one episode (paper Fig. 10): one colour per robot, start (○) and end (■)
    markers, obstacles as discs with their dashed safety circle ρ_o (moving obstacles: their paths too, the
    discs drawn at the final position), the target disk and the ρ_g success circle, the arena square.

    Args:
        rollout_td: a rollout with batch ``[B, T]`` or ``[T]`` (see :func:`episode_trace`).
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig`.
        env_index: which env of the batch to draw.
        ax: draw into these axes; ``None`` makes a new 5×5 in figure at dpi 100.
        title: axes title (default: none).

    Returns:
        The figure (``ax.figure`` when ``ax`` is given). Each robot path is a line with gid ``"robot_path"``.

    Examples:
        >>> from flock_torchrl.envs import FlockingEnv
        >>> from flock_torchrl.policies import OlfatiSaberController
        >>> from flock_torchrl.plotting import plot_trajectories
        >>> env = FlockingEnv(num_envs=2, scenario="static", seed=0)
        >>> rollout = env.rollout(60, OlfatiSaberController(env.config), break_when_any_done=False)
        >>> fig = plot_trajectories(rollout, env.config, env_index=1)
        >>> sum(line.get_gid() == "robot_path" for line in fig.axes[0].lines)
        3
    """
    if not isinstance(config, FlockingConfig):
        raise TypeError(f"config must be a FlockingConfig, got {type(config).__name__}")
    trace = episode_trace(rollout_td, env_index)
    if ax is None:
        fig = Figure(figsize=(5, 5), dpi=100, layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
    else:
        fig = ax.figure
    draw_arena(ax, trace, config)
    _draw_obstacles(ax, trace, config)
    colors = matplotlib.colormaps["tab10"]
    for i in range(trace.n_robots):
        path = trace.robot_pos[:, i]
        color = colors(i % 10)
        ax.plot(path[:, 0], path[:, 1], color=color, linewidth=1.5, gid=ROBOT_PATH_GID, label=f"robot {i}")
        ax.plot(*path[0], marker="o", color=color, markersize=5, linestyle="none")
        ax.plot(*path[-1], marker="s", color=color, markersize=5, linestyle="none")
    if title:
        ax.set_title(title)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    return fig
