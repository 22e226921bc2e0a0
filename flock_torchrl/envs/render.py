"""Headless RGB frames of one arena, drawn directly with numpy (no display, no figure library, any size).

A frame shows the arena walls, the target disk and its success circle ρ_g, the obstacles with their safety
circle ρ_o, the communication links between robots closer than ρ_c, and the robots as discs of their true
radius. :meth:`FlockingEnv.render <flock_torchrl.envs.FlockingEnv.render>` and the PettingZoo view's
``render()`` both draw through :func:`draw_frame`, so the two APIs return the same image for the same state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flock_torchrl.envs.config import FlockingConfig

__all__ = ["FrameStyle", "draw_frame"]

Color = tuple[int, int, int]


@dataclass(frozen=True)
class FrameStyle:
    """Size and colours of a rendered frame (the one source of their defaults).

    Attributes:
        width: frame width in pixels (320: robots of radius 0.05 in the 2 m arena are ~8 px wide, and a
            60-step episode stays under 20 MB as raw uint8 video).
        height: frame height in pixels (square by default, like the arena).
        margin: world-units border drawn around the arena when the whole arena is in view (walls stay visible).
        background: inside of the arena.
        outside: area beyond the walls.
        wall: the arena outline.
        target: the drawn target disk.
        success_ring: the success circle ρ_g around the target.
        obstacle: obstacle discs.
        safety_ring: each obstacle's safety circle ρ_o.
        link: communication links (‖p_i − p_j‖ ≤ ρ_c).
        robots: robot colours, cycled (the tab10 palette, as in the plotting module).
    """

    width: int = 320
    height: int = 320
    margin: float = 0.05
    background: Color = (255, 255, 255)
    outside: Color = (225, 225, 225)
    wall: Color = (0, 0, 0)
    target: Color = (166, 219, 160)
    success_ring: Color = (44, 160, 44)
    obstacle: Color = (105, 105, 105)
    safety_ring: Color = (160, 160, 160)
    link: Color = (31, 119, 180)
    robots: tuple[Color, ...] = (
        (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
        (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
    )


@dataclass(frozen=True)
class _View:
    """Maps world coordinates (y up) to pixel coordinates (row down) for a square world window."""

    center: np.ndarray  # [2], world
    scale: float  # pixels per world unit
    width: int
    height: int

    def to_pixels(self, points: np.ndarray) -> np.ndarray:
        """``[..., 2]`` world -> ``[..., 2]`` (column, row) in pixel units."""
        col = self.width / 2 + (points[..., 0] - self.center[0]) * self.scale
        row = self.height / 2 - (points[..., 1] - self.center[1]) * self.scale
        return np.stack([col, row], axis=-1)


def draw_frame(
    robot_pos: np.ndarray,
    obstacle_pos: np.ndarray,
    target_pos: np.ndarray,
    config: FlockingConfig,
    width: int | None = None,
    height: int | None = None,
    focus: int | None = None,
    style: FrameStyle = FrameStyle(),
) -> np.ndarray:
    """An ``[height, width, 3]`` uint8 RGB image of one arena state.

    Args:
        robot_pos: ``[N, 2]`` robot positions.
        obstacle_pos: ``[M, 2]`` obstacle positions.
        target_pos: ``[2]`` target position.
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig` (radii, ranges, arena size).
        width: frame width in pixels (``None``: ``style.width``).
        height: frame height in pixels (``None``: ``style.height``).
        focus: ``None`` shows the whole arena; a robot index centres the same-scale view on that robot.
        style: colours and default size.

    Examples:
        >>> import numpy as np
        >>> from flock_torchrl.envs import FlockingConfig
        >>> frame = draw_frame(np.zeros((3, 2)), np.zeros((0, 2)), np.array([0.9, 0.9]), FlockingConfig(), 64, 48)
        >>> frame.shape, frame.dtype
        ((48, 64, 3), dtype('uint8'))
    """
    width = style.width if width is None else width
    height = style.height if height is None else height
    for name, value in (("width", width), ("height", height)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise ValueError(f"frame {name} must be an int >= 1, got {value!r}")
    robot_pos = np.asarray(robot_pos, dtype=np.float64).reshape(-1, 2)
    obstacle_pos = np.asarray(obstacle_pos, dtype=np.float64).reshape(-1, 2)
    target_pos = np.asarray(target_pos, dtype=np.float64).reshape(2)
    if focus is not None and not 0 <= focus < len(robot_pos):
        raise ValueError(f"focus robot {focus!r} out of range for {len(robot_pos)} robots")
    half = config.arena_half_size
    view = _View(
        center=np.zeros(2) if focus is None else robot_pos[focus],
        scale=min(width, height) / (2 * (half + style.margin)),
        width=int(width),
        height=int(height),
    )
    image = np.empty((view.height, view.width, 3), dtype=np.uint8)
    image[:] = style.outside
    _fill_arena(image, view, half, style)
    _disc(image, view, target_pos, config.target_draw_radius, style.target)
    _ring(image, view, target_pos, config.goal_radius, style.success_ring)
    for center in obstacle_pos:
        _ring(image, view, center, config.rho_o, style.safety_ring)
        _disc(image, view, center, config.obstacle_radius, style.obstacle)
    for a, b in _links(robot_pos, config.rho_c):
        _segment(image, view, robot_pos[a], robot_pos[b], style.link)
    for i, center in enumerate(robot_pos):
        _disc(image, view, center, config.robot_radius, style.robots[i % len(style.robots)])
    return image


def _links(positions: np.ndarray, rho_c: float) -> list[tuple[int, int]]:
    """Pairs ``i < j`` within communication range."""
    dist = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    rows, cols = np.nonzero(np.triu(dist <= rho_c, k=1))
    return list(zip(rows.tolist(), cols.tolist()))


def _pixel_window(view: _View, center: np.ndarray, radius_px: float) -> tuple[slice, slice, np.ndarray, np.ndarray]:
    """The pixel box around a circle, clipped to the image, with the pixel-centre offsets from its centre."""
    col, row = view.to_pixels(center)
    reach = radius_px + 1.0
    r0, r1 = max(0, int(np.floor(row - reach))), min(view.height, int(np.ceil(row + reach)) + 1)
    c0, c1 = max(0, int(np.floor(col - reach))), min(view.width, int(np.ceil(col + reach)) + 1)
    dy = np.arange(r0, r1)[:, None] + 0.5 - row
    dx = np.arange(c0, c1)[None, :] + 0.5 - col
    return slice(r0, r1), slice(c0, c1), dx, dy


def _disc(image: np.ndarray, view: _View, center: np.ndarray, radius: float, color: Color) -> None:
    radius_px = max(radius * view.scale, 0.5)  # at least one pixel, so tiny discs never vanish
    rows, cols, dx, dy = _pixel_window(view, center, radius_px)
    image[rows, cols][dx**2 + dy**2 <= radius_px**2] = color


def _ring(image: np.ndarray, view: _View, center: np.ndarray, radius: float, color: Color) -> None:
    radius_px = radius * view.scale
    rows, cols, dx, dy = _pixel_window(view, center, radius_px)
    image[rows, cols][np.abs(np.hypot(dx, dy) - radius_px) <= 0.5] = color


def _segment(image: np.ndarray, view: _View, start: np.ndarray, end: np.ndarray, color: Color) -> None:
    (c0, r0), (c1, r1) = view.to_pixels(start), view.to_pixels(end)
    count = int(np.ceil(max(abs(c1 - c0), abs(r1 - r0)))) + 1  # one sample per pixel step: no gaps
    cols = np.floor(np.linspace(c0, c1, count)).astype(np.int64)
    rows = np.floor(np.linspace(r0, r1, count)).astype(np.int64)
    inside = (rows >= 0) & (rows < view.height) & (cols >= 0) & (cols < view.width)
    image[rows[inside], cols[inside]] = color


def _fill_arena(image: np.ndarray, view: _View, half: float, style: FrameStyle) -> None:
    """Arena interior in ``style.background``, its walls as a one-pixel outline in ``style.wall``."""
    (c0, r0), (c1, r1) = view.to_pixels(np.array([[-half, half], [half, -half]]))
    left, right = int(np.clip(np.floor(c0), 0, view.width)), int(np.clip(np.ceil(c1), 0, view.width))
    top, bottom = int(np.clip(np.floor(r0), 0, view.height)), int(np.clip(np.ceil(r1), 0, view.height))
    image[top:bottom, left:right] = style.background
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    for k in range(4):
        _segment(image, view, corners[k], corners[(k + 1) % 4], style.wall)
