"""How the flocking task scales with the number of robots N: the goal radius ρ_g(N) and the cohesion neighbours.

The paper's success radius ρ_g = 0.125 is sized for three robots. About three quarters of the targets lie within
0.1 m of a wall, and a target in the corner leaves only a quarter of its goal disk inside the arena, so more robots
cannot all reach it while keeping apart: at N = 6 the Olfati-Saber controller never succeeds. ρ_g(N) is therefore
the radius that provably holds N robots at a given spacing ``s`` in that worst case, a quarter disk:

* the candidate places are the points of a triangular lattice of spacing ``s`` with the corner as one lattice
  point and one row along a wall, inside the quadrant ``x, y ≥ 0`` (measured inward from the corner);
* in lattice coordinates ``(a, b)`` such a point sits at ``s·(a + b/2, b·√3/2)``, at distance ``s·√(a² + ab + b²)``
  from the corner, an integer under the root;
* ρ_g(N) is the distance of the N-th nearest such point, and never less than the paper's ρ_g.

Any two lattice points are ≥ s apart, so N robots on the N nearest places are at ≥ s from each other, all inside the
goal disk and inside the arena, for a target anywhere in the arena. With ``s = 0.125`` (ρ_n plus the 0.025 separation
margin of the tuned reward) N = 1, 2, 3 keep exactly 0.125: the paper's task is unchanged.

The cohesion reward (eq. 15) penalises robot i for every other robot beyond the communication range ρ_c (0.18 m
with the tuned rewards' margin). Six robots at least 0.125 apart span at least 0.238 m (a pentagon around a centre
is the tightest), so at N = 6 no formation earns it without paying the separation penalty, and learned flocks of
six crowded into each other. Robot i's cohesion therefore reads only its
``k(N) = ⌈N/2⌉`` nearest others (:func:`cohesion_neighbours`): all of them for N ≤ 3 (the paper's term), and for
larger flocks the fewest that still penalise every split of the flock: of two parts, the smaller has at most ⌊N/2⌋
robots, each with at most ``k - 1`` others in its part, so one of its ``k`` nearest lies across the split.
"""
from __future__ import annotations

import math
from functools import lru_cache

__all__ = ["cohesion_neighbours", "goal_lattice_norms", "goal_radius"]


@lru_cache(maxsize=None)
def goal_lattice_norms(n: int) -> tuple[int, ...]:
    """The squared distances, in units of ``s²``, of the ``n`` lattice places nearest the corner (ascending).

    Examples:
        >>> goal_lattice_norms(6)
        (0, 1, 1, 3, 3, 4)
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    # The places with a, b in [0, m), m = isqrt(n) + 1, are >= n and all within norm 3 m²; every place with
    # b >= 2m or x = a + b/2 >= 2m has norm >= 3 m², so the n nearest lie inside this window.
    extent = 2 * (math.isqrt(n) + 1)
    norms = sorted(
        a * a + a * b + b * b
        for b in range(extent)
        for a in range(-(b // 2), extent)  # x = a + b/2 >= 0
    )
    return tuple(norms[:n])


def goal_radius(n_robots: int, spacing: float, minimum: float) -> float:
    """ρ_g(N): the radius of the goal disk that holds ``n_robots`` at ``spacing`` in a corner, at least ``minimum``.

    Examples:
        >>> goal_radius(3, 0.125, 0.125), goal_radius(6, 0.125, 0.125), goal_radius(10, 0.125, 0.125)
        (0.125, 0.25, 0.33071891388307384)
    """
    return max(minimum, spacing * math.sqrt(goal_lattice_norms(n_robots)[-1]))


def cohesion_neighbours(n_robots: int) -> int:
    """``k(N) = ⌈N/2⌉``: how many of its nearest others robot i's cohesion reward reads (``N - 1`` for N ≤ 3).

    Examples:
        >>> [cohesion_neighbours(n) for n in (1, 2, 3, 6, 10, 20)]
        [0, 1, 2, 3, 5, 10]
    """
    if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 1:
        raise ValueError(f"n_robots must be an int >= 1, got {n_robots!r}")
    return min(n_robots - 1, (n_robots + 1) // 2)
