"""Which in-training evaluation becomes ``checkpoints/best.pt``.

``train.best_by=bar`` ranks evaluations by the quality bar (:class:`~flock_torchrl.metrics.QualityBar`): the
criteria met (success, CCBRR, CCBRO against the Olfati-Saber controller on the same validation episodes,
connectivity), then the smallest shortfall on the ones missed, then the margin, then the return;
``train.best_by=return`` by the return alone, which favoured crowded policies.
"""
from __future__ import annotations

from collections.abc import Mapping

import torch
from omegaconf import DictConfig

from flock_torchrl.envs import FlockingEnv
from flock_torchrl.metrics import QualityBar, episode_metrics


class BestCheckpointRule:
    """Scores evaluations so that the best one is the largest score (tuples compare element by element).

    The controller's reference metrics are computed once, on the evaluation env's own episodes, and kept in
    :attr:`reference` (a checkpoint saves it, so that a resumed run scores against the same numbers).

    Examples:
        >>> # rule = BestCheckpointRule(cfg, eval_env); rule.score(metrics) > best_score
    """

    def __init__(self, cfg: DictConfig, eval_env: FlockingEnv) -> None:
        self.best_by = cfg.train.best_by
        self.eval_env = eval_env
        self.eval_seed = cfg.train.eval_seed
        self.bar = QualityBar.for_flock(cfg.env.n_robots)
        self.scenario = cfg.env.scenario
        self.reference: dict[str, float] | None = None

    def score(self, metrics: Mapping[str, float]) -> tuple[float, ...]:
        """``(criteria met, -shortfall, margin, return)`` with ``best_by=bar``, ``(return,)`` with ``return``."""
        if self.best_by == "return":
            return (metrics["episode_return"],)
        return (*self.bar.score(metrics, self.controller_reference(), self.scenario), metrics["episode_return"])

    def scalars(self, score: tuple[float, ...]) -> dict[str, float]:
        """What TensorBoard shows of a score."""
        if self.best_by == "return":
            return {}
        return {"eval/bar_criteria_met": float(score[0]), "eval/bar_margin": float(score[2])}

    def controller_reference(self) -> dict[str, float]:
        if self.reference is None:
            from flock_torchrl.policies import OlfatiSaberController

            self.eval_env.set_seed(self.eval_seed)
            with torch.no_grad():
                rollout = self.eval_env.rollout(self.eval_env.config.max_steps, OlfatiSaberController(self.eval_env.config))
            self.reference = episode_metrics(rollout, self.eval_env.config)
        return self.reference
