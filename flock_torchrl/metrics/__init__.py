"""The paper's evaluation indices (§V.B): CCBRR, CCBRO, MDBRT, MDBRR, plus success, connectivity, return; and
their statistics over runs (:mod:`~flock_torchrl.metrics.aggregate`: IQM, stratified bootstrap, probability of
improvement)."""
from flock_torchrl.metrics.aggregate import (
    Interval, IntervalCurve, iqm, iqm_curve, iqm_interval, probability_of_improvement,
    probability_of_improvement_interval,
)
from flock_torchrl.metrics.episode import METRIC_KEYS, episode_metrics
from flock_torchrl.metrics.graph import is_connected, pairwise_distances
from flock_torchrl.metrics.quality_bar import QualityBar

__all__ = [
    "episode_metrics", "METRIC_KEYS", "is_connected", "pairwise_distances", "QualityBar",
    "Interval", "IntervalCurve", "iqm", "iqm_curve", "iqm_interval", "probability_of_improvement",
    "probability_of_improvement_interval",
]
