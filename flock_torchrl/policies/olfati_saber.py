"""The classical baseline: Olfati-Saber (2006) flocking with obstacles, the α-, β-, γ-agent algorithm.

The control law of robot i is

.. math::

    u_i = c^α_1 Σ_j φ_α(‖q_j - q_i‖_σ) n_{ij} + c^α_2 Σ_j a_{ij} (p_j - p_i)
        + c^β_1 Σ_k φ_β(‖\\hat q_k - q_i‖_σ) \\hat n_{ik} + c^β_2 Σ_k b_{ik} (\\hat p_k - p_i)
        - c^γ_1 σ_1(q_i - q_r) - c^γ_2 (p_i - p_r),

with the target as the γ-agent (``q_r = g``, ``p_r = 0``) and every round obstacle seen by robot i as a
β-agent (its projection onto the obstacle's boundary). The output is clipped to the robots' force limit.

Three choices adapt the algorithm, written for spacings of metres, to this 2 m arena, 0.1 s steps and
``|a| ≤ 2``, ``|v| ≤ 2`` (each measured on 200 episodes per scenario; see
:mod:`flock_torchrl.analysis.baseline_metrics`):

* ``length_scale``: the α- and β-terms evaluate their σ-geometry (σ-norms, ``n_ij``, bump functions) on
  positions in units of ``length_scale`` metres, by default the spacing ``d`` (so ``d`` is 1 unit). With
  ``ε = 0.1`` the σ-norm of a distance ``z ≪ 1/√ε`` is ``≈ z²/2``: taken in metres, every spacing here
  (≤ 0.2 m) is deep in that regime and the lattice force ``∝ (z² - d²)·z`` is at most 0.003·c1α m/s², far
  too weak against the navigation term (robots pile up on the target). In units of ``d`` Olfati-Saber's own
  gains (``c1α = 1``, ``c2α = 2``) hold the lattice with no robot-robot collision on ``free``; units of
  ``d/7`` (his ``d = 7``) saturate ``σ_1`` and make the lattice a stiff bang-bang spring that oscillates at
  ``dt = 0.1``. The velocity terms and the γ-term stay in metres. ``length_scale=1`` takes the algorithm
  literally, in metres.
* ``beta_radius`` ``R_k``: the physical ``obstacle_radius`` (0.05) by default, not ``ρ_o`` (0.1). The
  β-repulsion acts on the gap ``‖q_i - y_k‖ - R_k`` below ``d' = 0.6 d = 0.09``. With ``R_k = obstacle_radius``
  the safety circle ``ρ_o`` lies at gap 0.05, inside that zone, where the repulsion is strong. With
  ``R_k = ρ_o`` the β-agent sits on the safety circle itself, where the σ-gradient ``\\hat n_{ik}`` (and with
  it the repulsion) fades to 0. Measured (static, defaults otherwise): ``R_k = ρ_o`` gives success 0.950 vs
  0.965, CCBRR 0.85 vs 0.25, CCBRO 1.38 vs 0.88. A robot inside the disc ``R_k`` is pushed outwards (the β-agent is mirrored to its obstacle side).
* ``lookahead``: the α/β/γ terms are evaluated at the positions predicted ``lookahead · dt`` ahead at
  constant velocity (obstacles too, with their velocity); *which* obstacles count is still decided on the
  current positions (perception is not extended). The env integrates ``p' = p + v·dt`` with the *old*
  velocity, so a force first moves a robot two steps later, and stopping from ~1 m/s at 2 m/s² takes another
  0.25 m, while the β-zone (0.14 m from an obstacle's centre) is crossed in about one step. Measured on
  static (200 episodes): CCBRO 2.6 without prediction, 1.4 / 0.9 / 1.2 with 2 / 3 / 4 steps.

The γ gains are a PD law tuned to cross the ~1.7 m from the start to the target corner and brake within the
60 steps: ``c1γ = 4`` (``σ_1`` in metres) pulls with more than the 2 m/s² limit (clipped) far away and has a stiffness of
4 s⁻² near the target, ``c2γ = 3`` gives a damping ratio ``3/(2·2) = 0.75`` and a terminal speed
``c1γ σ_1 / c2γ ≈ 1.1 m/s``. (Olfati-Saber's ``c1γ = 1.2``, ``c2γ = 2√1.2`` cruises at 0.55 m/s and takes
~5 s to settle.) ``c1β = 10`` (not 4.5): the repulsion must beat the ~2 m/s² navigation pull near contact.
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from flock_torchrl.envs.config import FlockingConfig
from flock_torchrl.envs.dynamics import planar_norm
from flock_torchrl.envs.perception import communication_graph, pairwise_offsets, perceived_obstacles, shared_perception

__all__ = [
    "OlfatiSaberController",
    "sigma_norm",
    "sigma_grad",
    "sigma_1",
    "sigma_1_vector",
    "bump",
    "phi",
    "phi_alpha",
    "phi_beta",
    "perceived_obstacles",
]


def sigma_norm(z: torch.Tensor, eps: float = 0.1) -> torch.Tensor:
    """σ-norm ``‖z‖_σ = (√(1 + ε‖z‖²) - 1) / ε`` over the last dimension (differentiable everywhere)."""
    return (torch.sqrt(1.0 + eps * (z * z).sum(-1)) - 1.0) / eps


def sigma_grad(z: torch.Tensor, eps: float = 0.1) -> torch.Tensor:
    """Gradient of the σ-norm, ``n = z / √(1 + ε‖z‖²)``, same shape as ``z``."""
    return z / torch.sqrt(1.0 + eps * (z * z).sum(-1, keepdim=True))


def sigma_1(z: torch.Tensor) -> torch.Tensor:
    """Scalar ``σ_1(z) = z / √(1 + z²)`` elementwise (use :func:`sigma_1_vector` for the vector form)."""
    return z / torch.sqrt(1.0 + z * z)


def sigma_1_vector(z: torch.Tensor) -> torch.Tensor:
    """Vector ``σ_1(z) = z / √(1 + ‖z‖²)`` over the last dimension (the γ-term's saturation)."""
    return z / torch.sqrt(1.0 + (z * z).sum(-1, keepdim=True))


def bump(z: torch.Tensor, h: float) -> torch.Tensor:
    """Bump function ``ρ_h``: 1 on ``[0, h)``, ``½[1 + cos(π(z - h)/(1 - h))]`` on ``[h, 1]``, 0 beyond."""
    if not 0.0 <= h < 1.0:
        raise ValueError(f"bump parameter h must lie in [0, 1), got {h!r}")
    ramp = 0.5 * (1.0 + torch.cos(math.pi * (z - h) / (1.0 - h)))
    return torch.where(z < h, torch.ones_like(z), torch.where(z <= 1.0, ramp, torch.zeros_like(z)))


def phi(z: torch.Tensor, a: float = 5.0, b: float = 5.0) -> torch.Tensor:
    """Uneven sigmoid ``φ(z) = ½[(a + b) σ_1(z + c) + (a - b)]`` with ``c = |a - b| / √(4ab)`` (so ``φ(0) = 0``)."""
    if not (0 < a <= b):
        raise ValueError(f"phi needs 0 < a <= b, got a={a!r}, b={b!r}")
    c = abs(a - b) / math.sqrt(4.0 * a * b)
    return 0.5 * ((a + b) * sigma_1(z + c) + (a - b))


def phi_alpha(z: torch.Tensor, r_alpha: float, d_alpha: float, h: float = 0.2, a: float = 5.0, b: float = 5.0) -> torch.Tensor:
    """α action function ``φ_α(z) = ρ_h(z / r_α) φ(z - d_α)`` (``z``, ``r_α``, ``d_α`` are σ-norms)."""
    return bump(z / r_alpha, h) * phi(z - d_alpha, a, b)


def phi_beta(z: torch.Tensor, d_beta: float, h: float = 0.9) -> torch.Tensor:
    """β (repulsive) action function ``φ_β(z) = ρ_h(z / d_β)(σ_1(z - d_β) - 1)`` (≤ 0)."""
    return bump(z / d_beta, h) * (sigma_1(z - d_beta) - 1.0)


def _clip_norm(vectors: torch.Tensor, max_norm: float) -> torch.Tensor:
    # torch.renorm would do this but adds 1e-7 to the norm, changing every clipped force slightly; the env's
    # envs.dynamics.clip_norm wants env-last [..., 2, B] vectors.
    norm = torch.linalg.vector_norm(vectors, dim=-1, keepdim=True)
    return vectors * torch.clamp(max_norm / norm.clamp_min(torch.finfo(vectors.dtype).tiny), max=1.0)


class OlfatiSaberController(TensorDictModuleBase):
    """Olfati-Saber's flocking-with-obstacles controller as a TorchRL policy module.

    Reads the true state ``("state", ...)`` (robot positions and velocities, obstacle positions, target) and
    writes the force ``("agents", "action")`` ``[*B, N, 2]``, with norm at most the force limit. Fully
    vectorized over any batch shape and robots; runs on the device of its input. See the module docstring for
    the equations and the arena scaling.

    Args:
        config: the env's :class:`~flock_torchrl.envs.FlockingConfig` (gives ρ_c, ρ_p, the obstacle radius
            and the force limit).
        spacing: desired inter-robot distance ``d`` (m), inside ``(ρ_n, ρ_c)``.
        range_ratio: interaction range ``r = range_ratio · d``.
        obstacle_spacing_ratio: desired robot-obstacle gap ``d' = obstacle_spacing_ratio · d``.
        length_scale: unit (m) of the α/β σ-geometry; ``None`` takes ``spacing``.
        eps: σ-norm parameter ε.
        h_alpha, h_beta: bump parameters of the α- and β-terms.
        a, b: parameters of the uneven sigmoid φ.
        c1_alpha, c2_alpha: lattice and velocity-alignment gains (``c2_alpha=None``: ``2√c1_alpha``).
        c1_beta, c2_beta: obstacle repulsion and damping gains (``c2_beta=None``: ``2√c1_beta``).
        c1_gamma, c2_gamma: navigation gains (position, damping) towards the target.
        beta_radius: obstacle radius ``R_k`` of the β-projection; ``None`` takes ``config.obstacle_radius``.
        use_perception: only obstacles perceived under the shared-perception rule act on a robot.
        lookahead: evaluate the terms at the positions predicted this many steps (of ``config.dt``) ahead.
        max_force: force-norm limit; ``None`` takes ``config.max_force``.
        goal_tolerance: the γ-pull acts on the distance to the disk of this radius around the target; ``None``
            takes ``config.goal_radius - config.rho_g`` (0 for N ≤ 3, the paper's point target).

    Examples:
        >>> from flock_torchrl.envs import FlockingEnv
        >>> from flock_torchrl.policies import OlfatiSaberController
        >>> env = FlockingEnv(num_envs=8, scenario="free", seed=0)
        >>> policy = OlfatiSaberController(env.config)
        >>> td = env.rollout(60, policy, break_when_any_done=False)
        >>> td["agents", "action"].shape
        torch.Size([8, 60, 3, 2])
        >>> bool(td["agents", "action"].norm(dim=-1).max() <= env.config.max_force + 1e-5)
        True
    """

    def __init__(
        self,
        config: FlockingConfig,
        *,
        spacing: float = 0.15,
        range_ratio: float = 1.2,
        obstacle_spacing_ratio: float = 0.6,
        length_scale: float | None = None,
        eps: float = 0.1,
        h_alpha: float = 0.2,
        h_beta: float = 0.9,
        a: float = 5.0,
        b: float = 5.0,
        c1_alpha: float = 1.0,
        c2_alpha: float | None = None,
        c1_beta: float = 10.0,
        c2_beta: float | None = None,
        c1_gamma: float = 4.0,
        c2_gamma: float = 3.0,
        beta_radius: float | None = None,
        use_perception: bool = True,
        lookahead: float = 3.0,
        max_force: float | None = None,
        goal_tolerance: float | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(config, FlockingConfig):
            raise TypeError(f"config must be a FlockingConfig, got {type(config).__name__}")
        if not config.rho_n < spacing < config.rho_c:
            raise ValueError(f"spacing={spacing!r} must lie in (rho_n, rho_c) = ({config.rho_n}, {config.rho_c})")
        positive = dict(range_ratio=range_ratio, obstacle_spacing_ratio=obstacle_spacing_ratio, eps=eps)
        if length_scale is not None:
            positive["length_scale"] = length_scale
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if range_ratio <= 1.0:
            raise ValueError(f"range_ratio must be > 1 (interaction range beyond the spacing), got {range_ratio!r}")
        gains = dict(c1_alpha=c1_alpha, c1_beta=c1_beta, c1_gamma=c1_gamma, c2_gamma=c2_gamma)
        for name, value in gains.items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.config = config
        self.spacing = spacing
        self.length_scale = spacing if length_scale is None else length_scale
        self.eps = eps
        self.h_alpha, self.h_beta, self.a, self.b = h_alpha, h_beta, a, b
        self.c1_alpha = c1_alpha
        self.c2_alpha = 2.0 * math.sqrt(c1_alpha) if c2_alpha is None else c2_alpha
        self.c1_beta = c1_beta
        self.c2_beta = 2.0 * math.sqrt(c1_beta) if c2_beta is None else c2_beta
        self.c1_gamma, self.c2_gamma = c1_gamma, c2_gamma
        self.beta_radius = config.obstacle_radius if beta_radius is None else beta_radius
        self.use_perception = use_perception
        if not (math.isfinite(lookahead) and lookahead >= 0):
            raise ValueError(f"lookahead must be a finite number >= 0, got {lookahead!r}")
        self.lookahead = lookahead
        self.max_force = config.max_force if max_force is None else max_force
        # The goal disk grows with N (FlockingConfig.goal_radius); the pull stops that much short of the target so
        # that N robots spread over it. 0 for N <= 3: the paper's point target.
        self.goal_tolerance = config.goal_radius - config.rho_g if goal_tolerance is None else goal_tolerance
        if not (math.isfinite(self.goal_tolerance) and self.goal_tolerance >= 0):
            raise ValueError(f"goal_tolerance must be a finite number >= 0, got {goal_tolerance!r}")
        # σ-norms of the desired spacing, the interaction range and the obstacle gap, in length_scale units.
        scale = torch.tensor([spacing, range_ratio * spacing, obstacle_spacing_ratio * spacing]) / self.length_scale
        d_alpha, r_alpha, d_beta = sigma_norm(scale.unsqueeze(-1), eps).tolist()
        self.d_alpha, self.r_alpha, self.d_beta = d_alpha, r_alpha, d_beta
        self.in_keys = [
            ("state", "robot_pos"),
            ("state", "robot_vel"),
            ("state", "obstacle_pos"),
            ("state", "obstacle_vel"),
            ("state", "target_pos"),
        ]
        self.out_keys = [("agents", "action")]

    # ------------------------------------------------------------------ terms
    def alpha_term(self, pos: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
        """Lattice and velocity alignment, ``[*B, N, 2]``."""
        offset = pos.unsqueeze(-3) - pos.unsqueeze(-2)  # [*B, N, N, 2]: q_j - q_i at [i, j]
        z = offset / self.length_scale
        dist_sigma = sigma_norm(z, self.eps)
        not_self = ~torch.eye(pos.shape[-2], dtype=torch.bool, device=pos.device)
        weight = phi_alpha(dist_sigma, self.r_alpha, self.d_alpha, self.h_alpha, self.a, self.b) * not_self
        lattice = (weight.unsqueeze(-1) * sigma_grad(z, self.eps)).sum(-2)
        adjacency = bump(dist_sigma / self.r_alpha, self.h_alpha) * not_self
        alignment = (adjacency.unsqueeze(-1) * (vel.unsqueeze(-3) - vel.unsqueeze(-2))).sum(-2)
        return self.c1_alpha * lattice + self.c2_alpha * alignment

    def beta_term(
        self, pos: torch.Tensor, vel: torch.Tensor, obstacle_pos: torch.Tensor, seen: torch.Tensor | None
    ) -> torch.Tensor:
        """Obstacle avoidance through the β-agents (projections on the round obstacles), ``[*B, N, 2]``."""
        rel = pos.unsqueeze(-2) - obstacle_pos.unsqueeze(-3)  # [*B, N, M, 2]: q_i - y_k
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
        outward = rel / dist.clamp_min(1e-9)  # the unit vector a of the β-projection
        # q̂_k - q_i = (R_k - ‖q_i - y_k‖) a; the absolute gap keeps the β-agent on the obstacle side of a
        # robot that has entered the disc, so the repulsion always points outwards.
        gap = (dist - self.beta_radius).abs()
        z = -gap * outward / self.length_scale
        dist_sigma = sigma_norm(z, self.eps)
        weight = phi_beta(dist_sigma, self.d_beta, self.h_beta)
        repulsion = weight.unsqueeze(-1) * sigma_grad(z, self.eps)
        mu = self.beta_radius / dist.clamp_min(1e-9)
        vel_i = vel.unsqueeze(-2)
        beta_vel = mu * (vel_i - (vel_i * outward).sum(-1, keepdim=True) * outward)  # μ P p_i
        damping = bump(dist_sigma / self.d_beta, self.h_beta).unsqueeze(-1) * (beta_vel - vel_i)
        per_obstacle = self.c1_beta * repulsion + self.c2_beta * damping
        if seen is not None:
            per_obstacle = per_obstacle * seen.unsqueeze(-1).to(per_obstacle.dtype)
        return per_obstacle.sum(-2)

    def gamma_term(self, pos: torch.Tensor, vel: torch.Tensor, target_pos: torch.Tensor) -> torch.Tensor:
        """Navigation towards the static γ-agent at the target (``p_r = 0``), ``[*B, N, 2]``.

        With a ``goal_tolerance`` the pull acts on the offset to the disk of that radius around the target instead
        of the target point, so inside it only the lattice places the robots.
        """
        offset = pos - target_pos.unsqueeze(-2)
        if self.goal_tolerance > 0:
            dist = torch.linalg.vector_norm(offset, dim=-1, keepdim=True)
            offset = offset * ((dist - self.goal_tolerance).clamp_min(0) / dist.clamp_min(self.goal_tolerance))
        return -self.c1_gamma * sigma_1_vector(offset) - self.c2_gamma * vel

    def control(
        self,
        pos: torch.Tensor,
        vel: torch.Tensor,
        obstacle_pos: torch.Tensor,
        target_pos: torch.Tensor,
        obstacle_vel: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The clipped force ``[*B, N, 2]`` from plain tensors (``pos``/``vel`` ``[*B, N, 2]``,
        ``obstacle_pos``/``obstacle_vel`` ``[*B, M, 2]``, ``target_pos`` ``[*B, 2]``).

        Perception is decided on the current positions; the α/β/γ terms on the positions predicted
        ``lookahead`` steps ahead (obstacles move with ``obstacle_vel`` if given, else they stay).
        """
        if pos.shape[-1] != 2 or vel.shape != pos.shape:
            raise ValueError(f"robot_pos and robot_vel must both be [*B, N, 2], got {list(pos.shape)}, {list(vel.shape)}")
        if target_pos.shape != pos.shape[:-2] + (2,):
            raise ValueError(f"target_pos must be [*B, 2] = {list(pos.shape[:-2]) + [2]}, got {list(target_pos.shape)}")
        has_obstacles = obstacle_pos.shape[-2] > 0
        seen = None
        if has_obstacles and self.use_perception:  # what the robots sense now, not where they will be
            seen = perceived_obstacles(pos, obstacle_pos, self.config.rho_c, self.config.rho_p)
        horizon = self.lookahead * self.config.dt
        if horizon:
            pos = pos + horizon * vel
            if obstacle_vel is not None:
                obstacle_pos = obstacle_pos + horizon * obstacle_vel
        force = self.gamma_term(pos, vel, target_pos)
        if pos.shape[-2] > 1:
            force = force + self.alpha_term(pos, vel)
        if has_obstacles:
            force = force + self.beta_term(pos, vel, obstacle_pos, seen)
        return _clip_norm(force, self.max_force)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pos = tensordict.get(("state", "robot_pos"))
        vel = tensordict.get(("state", "robot_vel"))
        obstacle_pos = tensordict.get(("state", "obstacle_pos"), None)
        if obstacle_pos is None:
            obstacle_pos = pos.new_zeros(*pos.shape[:-2], 0, 2)
        obstacle_vel = tensordict.get(("state", "obstacle_vel"), None)
        target_pos = tensordict.get(("state", "target_pos"))
        tensordict.set(("agents", "action"), self.control(pos, vel, obstacle_pos, target_pos, obstacle_vel))
        return tensordict
