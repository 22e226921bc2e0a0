"""One robot's observation from what it measures on board, in NumPy alone: the robot's side of the contract.

A robot running an exported policy (``flock-export CHECKPOINT OUT.onnx``) builds its input from local
measurements only (paper Fig. 2):

* its own position and velocity, and the target's position (the mission's goal);
* each other robot's position and velocity, as received over the radio. The observation holds every other robot
  (robot ids increasing), as in training; where one is out of communication range the robot still needs its
  relative state (the policy was trained with it: the flock's robots share their states);
* the obstacles it senses itself (within ``rho_p``) or that a robot within ``rho_c`` of it senses (one hop of
  communication), each with its position and velocity. Obstacles it cannot perceive are zeros in the observation.

:func:`robot_observation` turns those into the ``obs_dim`` vector that the env's ``("agents", "observation")``
holds for that robot (``6 + 4 (N - 1) + 5 M`` floats), so that the exported actor sees on board what it saw in
training.
"""
from __future__ import annotations

import numpy as np

__all__ = ["robot_observation"]


def robot_observation(
    robot: int,
    robot_pos: np.ndarray,
    robot_vel: np.ndarray,
    target_pos: np.ndarray,
    obstacle_pos: np.ndarray,
    obstacle_vel: np.ndarray,
    rho_c: float,
    rho_p: float,
    nearest_first: bool = True,
    neighbour_slots: int | None = None,
) -> np.ndarray:
    """Robot ``robot``'s observation, float32 ``[6 + 4 (N - 1) + 5 M]`` (``[6 + 5 K + 5 M]`` with ``neighbour_slots``).

    Layout: own position (2), own velocity (2), target minus own position (2), the other robots' positions
    relative to it (2 (N - 1), ids increasing), their velocities relative to its own (2 (N - 1)), then one block
    per obstacle slot: relative position (2), relative velocity (2), perceived flag (1), zeros where not
    perceived. With ``nearest_first`` (the env's ``obstacle_order=nearest``, the default) the perceived
    obstacles fill the slots nearest first (equally near ones by index), the others follow by index; otherwise
    slot k holds obstacle k. With ``neighbour_slots`` K (the env's ``observed_neighbours``, the local layout) the
    other robots' part is instead K blocks (relative position, relative velocity, 1) of the K nearest other
    robots, nearest first, zeros where the flock has fewer.

    Args:
        robot: this robot's id ``i`` in ``[0, N)``.
        robot_pos, robot_vel: every robot's position and velocity ``[N, 2]`` (this robot's own included).
        target_pos: the target's position ``[2]``.
        obstacle_pos, obstacle_vel: the obstacles' positions and velocities ``[M, 2]`` (their true values; only
            those this robot perceives enter the observation).
        rho_c: communication range (the env's ``rho_c``).  rho_p: sensing range (the env's ``rho_p``).
        nearest_first: the obstacle order the policy was trained with.
        neighbour_slots: the env's ``observed_neighbours`` the policy was trained with (``None``: every robot).

    Examples:
        >>> pos = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 1.0]])
        >>> obs = robot_observation(0, pos, np.zeros((3, 2)), np.array([0.5, 0.5]), np.array([[0.0, 0.3]]),
        ...                         np.zeros((1, 2)), rho_c=0.2, rho_p=0.35)
        >>> obs.shape, obs[4:6].tolist(), obs[6:8].tolist(), obs[-5:].tolist()
        ((19,), [0.5, 0.5], [0.10000000149011612, 0.0], [0.0, 0.30000001192092896, 0.0, 0.0, 1.0])
    """
    robot_pos, robot_vel = np.asarray(robot_pos, np.float32), np.asarray(robot_vel, np.float32)
    obstacle_pos = np.asarray(obstacle_pos, np.float32).reshape(-1, 2)
    obstacle_vel = np.asarray(obstacle_vel, np.float32).reshape(-1, 2)
    n = robot_pos.shape[0]
    own_pos, own_vel = robot_pos[robot], robot_vel[robot]
    others = [j for j in range(n) if j != robot]
    offsets = obstacle_pos - own_pos  # [M, 2]
    distance = np.linalg.norm(offsets, axis=-1)
    seen = _perceived(robot, robot_pos, obstacle_pos, rho_c, rho_p)
    blocks = np.concatenate([offsets * seen[:, None], (obstacle_vel - own_vel) * seen[:, None],
                             seen[:, None].astype(np.float32)], axis=-1)  # [M, 5]
    if nearest_first:
        key = np.where(seen, distance, np.inf)
        blocks = blocks[np.argsort(key, kind="stable")]
    if neighbour_slots is None:
        robots = [(robot_pos[others] - own_pos).reshape(-1), (robot_vel[others] - own_vel).reshape(-1)]
    else:
        robots = [_nearest_robots(robot, robot_pos, robot_vel, neighbour_slots).reshape(-1)]
    return np.concatenate([
        own_pos, own_vel, np.asarray(target_pos, np.float32) - own_pos, *robots, blocks.reshape(-1),
    ]).astype(np.float32)


def _nearest_robots(robot: int, robot_pos: np.ndarray, robot_vel: np.ndarray, slots: int) -> np.ndarray:
    """The local layout's ``[slots, 5]`` blocks of ``robot``'s nearest others, nearest first, zero-padded."""
    offsets, rel_vel = robot_pos - robot_pos[robot], robot_vel - robot_vel[robot]
    distance = np.linalg.norm(offsets, axis=-1)
    distance[robot] = np.inf
    nearest = np.argsort(distance, kind="stable")[: min(slots, robot_pos.shape[0] - 1)]
    blocks = np.zeros((slots, 5), np.float32)
    blocks[: nearest.size] = np.concatenate([offsets[nearest], rel_vel[nearest], np.ones((nearest.size, 1))], -1)
    return blocks


def _perceived(robot: int, robot_pos: np.ndarray, obstacle_pos: np.ndarray, rho_c: float, rho_p: float) -> np.ndarray:
    """Which obstacles ``robot`` knows of ``[M]``: within ``rho_p`` of it, or of a robot within ``rho_c`` of it."""
    sensed = np.linalg.norm(obstacle_pos[None] - robot_pos[:, None], axis=-1) <= rho_p  # [N, M]
    in_range = np.linalg.norm(robot_pos - robot_pos[robot], axis=-1) <= rho_c
    in_range[robot] = True
    return sensed[in_range].any(axis=0)
