"""Statistics over runs that hold up with a few seeds, as rliable (Agarwal et al., 2021, "Deep RL at the Edge of
the Statistical Precipice") defines them.

* the interquartile mean (IQM): the mean of the middle 50% of the scores, as ``scipy.stats.trim_mean(x, 0.25)``
  (with n runs, ``int(n / 4)`` are cut from each end: 4 runs -> the mean of the middle 2, 3 runs -> the mean);
* the stratified bootstrap: each task's runs (here a task is a scenario, its runs are the seeds) are resampled with
  replacement, independently of the other tasks' and the other algorithm's; the interval is the percentile
  interval (95% by default) of the statistic over the resamples, drawn from a generator seeded with ``seed``, so
  the same scores give the same interval;
* the probability of improvement ``P(X > Y)``: per task the mean over all pairs of runs of ``[x > y] + 0.5 [x == y]``
  (the Mann-Whitney U over ``n m``), averaged over tasks; its interval from the same stratified bootstrap.

Why SciPy and not rliable: ``pip install rliable`` (1.2.0) would leave torch and numpy as they are but pulls ten
packages into the pinned stack (arch, statsmodels, pandas, seaborn, patsy, formulaic, narwhals, wrapt,
interface-meta and SciPy itself) for three functions; SciPy alone brings ``stats.bootstrap``, whose independent
resampling of several samples (``paired=False``) is the stratified bootstrap, with ``method="percentile"`` as
rliable's. The IQM is a sort and a mean here (checked against ``scipy.stats.trim_mean`` in the tests). A task with
a single run is no sample SciPy resamples (it wants two observations): it is held fixed, which is what resampling
one run with replacement gives.

An interval of an IQM (or of a probability) computed this way never leaves the range of the scores (of [0, 1]):
every resample's IQM is a mean of scores some run took, and a percentile lies between two resample values. So a
success interval stays in [0, 1] and a contact-count interval at or above 0, unlike a t-interval around a mean.
(Values and bounds are clipped to that range: a mean of equal scores can round one ulp above them.)

Scores may hold NaN for a run that lacks the metric; those are left out (``n`` counts the rest). Library code: it
computes, it prints nothing.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CONFIDENCE", "N_RESAMPLES", "SEED", "Interval", "IntervalCurve", "iqm", "iqm_curve", "iqm_interval",
    "probability_of_improvement", "probability_of_improvement_interval",
]

CONFIDENCE = 0.95
N_RESAMPLES = 10_000  # a percentile interval's bounds settle at a few thousand resamples (Efron & Tibshirani)
SEED = 0
_RESAMPLED_ELEMENTS = 4_000_000  # at most this many resampled scores held at once (SciPy's ``batch``)

Scores = ArrayLike | Sequence[ArrayLike]


@dataclass(frozen=True)
class Interval:
    """A statistic and its bootstrap interval ``[low, high]``, over ``n`` runs (all tasks together).

    ``n == 0`` (no scores): all three are NaN. ``n == 1`` or every task with a single run: ``low == value == high``.
    """

    value: float
    low: float
    high: float
    n: int


@dataclass(frozen=True)
class IntervalCurve:
    """:class:`Interval` step by step: ``value``, ``low``, ``high`` and ``n`` (runs that reached the step) of
    shape ``[steps]``; NaN where no run has reached a step."""

    value: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray


# --------------------------------------------------------------------------- point statistics
def iqm(scores: ArrayLike, axis: int = -1) -> np.ndarray | float:
    """The interquartile mean along ``axis``: with n scores, ``int(n / 4)`` cut from each end and the rest
    averaged, as ``scipy.stats.trim_mean(scores, 0.25, axis)`` (sorted here: ~2.5x faster on the short run axis
    of a bootstrap). NaN-unaware.

    Examples:
        >>> float(iqm([0.0, 1.0, 2.0, 100.0]))  # the middle two of four
        1.5
        >>> float(iqm([3.0, 1.0, 2.0]))  # three: nothing cut, the mean
        2.0
    """
    ordered = np.sort(np.asarray(scores, dtype=np.float64), axis=axis)
    n = ordered.shape[axis]
    cut = int(0.25 * n)
    return np.take(ordered, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``P(X > Y)`` of one task along the last axis (batch axes broadcast): mean of ``[x > y] + 0.5 [x == y]``."""
    x, y = x[..., :, None], y[..., None, :]
    return ((x > y) + 0.5 * (x == y)).mean(axis=(-2, -1))


def probability_of_improvement(x: Scores, y: Scores, *, higher_is_better: bool = True) -> float:
    """``P(X > Y)``: how likely a run of X scores better than a run of Y on the same task, averaged over tasks.

    ``x`` and ``y``: one task's scores (1-D), or a sequence of tasks' scores (the same tasks, in the same order).
    ``higher_is_better=False`` (contact counts, distances) reads "better" as lower: ``P(X < Y)``. NaN when a task
    has no scores for one of them.

    Examples:
        >>> probability_of_improvement([1.0, 2.0, 3.0], [2.0, 2.0])  # pairs: 0+0, .5+.5, 1+1 of 6
        0.5
        >>> probability_of_improvement([0.0, 1.0], [1.0, 3.0], higher_is_better=False)  # P(X < Y)
        0.875
    """
    x_tasks, y_tasks = _paired_tasks(x, y, higher_is_better)
    if any(t.size == 0 for t in (*x_tasks, *y_tasks)):
        return float("nan")
    return float(np.mean([_improvement(a, b) for a, b in zip(x_tasks, y_tasks)]))


# --------------------------------------------------------------------------- intervals
def iqm_interval(
    scores: Scores, *, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES, seed: int = SEED
) -> Interval:
    """The IQM of all runs of all tasks and its stratified-bootstrap percentile interval.

    ``scores``: one task's runs (1-D), or a sequence of tasks' runs (ragged: each task its own number). NaN scores
    are left out. The same scores and ``seed`` give the same interval.

    Examples:
        >>> iqm_interval([0.5, 0.5, 0.5])
        Interval(value=0.5, low=0.5, high=0.5, n=3)
        >>> interval = iqm_interval([0.0, 0.2, 0.9, 1.0])
        >>> 0.0 <= interval.low <= interval.value <= interval.high <= 1.0, interval.value
        (True, 0.55)
    """
    tasks = [t for t in _tasks(scores) if t.size]
    n = sum(t.size for t in tasks)
    if n == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)

    def statistic(*samples: np.ndarray) -> np.ndarray:
        return iqm(np.concatenate(samples, axis=-1))

    value = statistic(*tasks)
    low, high = _bootstrap(statistic, tasks, confidence, n_resamples, seed)
    runs = np.concatenate(tasks)
    value, low, high = _within(runs.min(), runs.max(), value, low, high)
    return Interval(float(value), float(low), float(high), n)


def probability_of_improvement_interval(
    x: Scores, y: Scores, *, higher_is_better: bool = True, confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES, seed: int = SEED,
) -> Interval:
    """:func:`probability_of_improvement` and its stratified-bootstrap percentile interval: X's and Y's runs are
    resampled independently within each task. ``n``: X's runs plus Y's. Inside [0, 1] always.

    Examples:
        >>> probability_of_improvement_interval([1.0, 1.0], [0.0, 0.0])  # every pair: X better
        Interval(value=1.0, low=1.0, high=1.0, n=4)
    """
    x_tasks, y_tasks = _paired_tasks(x, y, higher_is_better)
    n = sum(t.size for t in (*x_tasks, *y_tasks))
    if any(t.size == 0 for t in (*x_tasks, *y_tasks)):
        return Interval(float("nan"), float("nan"), float("nan"), n)
    count = len(x_tasks)

    def statistic(*samples: np.ndarray) -> np.ndarray:
        per_task = [_improvement(a, b) for a, b in zip(samples[:count], samples[count:])]
        return np.mean(per_task, axis=0)

    value = statistic(*x_tasks, *y_tasks)
    low, high = _bootstrap(statistic, [*x_tasks, *y_tasks], confidence, n_resamples, seed)
    value, low, high = _within(0.0, 1.0, value, low, high)
    return Interval(float(value), float(low), float(high), n)


def iqm_curve(
    scores: ArrayLike | Sequence[ArrayLike], *, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
    seed: int = SEED,
) -> IntervalCurve:
    """:func:`iqm_interval` at every step of learning curves: ``scores`` is ``[runs, steps]`` for one task, or a
    sequence of such arrays (one per task, the same steps). NaN marks a step a run has not reached (a run still
    going); each step uses the runs that have reached it.

    Steps whose runs are the same are bootstrapped together (one SciPy call, the same resampled runs at each), so
    a curve costs a few calls, not one per step.

    Examples:
        >>> curve = iqm_curve([[0.0, 1.0, np.nan], [1.0, 1.0, 1.0]])
        >>> curve.value.tolist(), curve.n.tolist(), bool(curve.low[1] == curve.high[1] == 1.0)
        ([0.5, 1.0, 1.0], [2, 2, 1], True)
    """
    tasks = _curve_tasks(scores)
    stacked = np.concatenate(tasks, axis=0)
    steps = stacked.shape[1]
    value, low, high = (np.full(steps, np.nan) for _ in range(3))
    present = ~np.isnan(stacked)
    count = present.sum(axis=0)
    owner = np.repeat(np.arange(len(tasks)), [t.shape[0] for t in tasks])
    patterns, which = np.unique(present, axis=1, return_inverse=True)
    for pattern_index, pattern in enumerate(patterns.T):
        if not pattern.any():
            continue
        columns = np.flatnonzero(which.reshape(-1) == pattern_index)
        # per task: its runs that reached these steps, as [steps, runs] (the runs along the resampled last axis)
        samples = [stacked[np.ix_(pattern & (owner == t), columns)].T for t in range(len(tasks))]
        samples = [s for s in samples if s.shape[-1]]

        def statistic(*resampled: np.ndarray) -> np.ndarray:
            return iqm(np.concatenate(resampled, axis=-1))

        runs = np.concatenate(samples, axis=-1)
        value[columns], low[columns], high[columns] = _within(
            runs.min(axis=-1), runs.max(axis=-1), statistic(*samples),
            *_bootstrap(statistic, samples, confidence, n_resamples, seed))
    return IntervalCurve(value, low, high, count)


# --------------------------------------------------------------------------- the stratified bootstrap
def _bootstrap(
    statistic: Callable[..., np.ndarray], samples: list[np.ndarray], confidence: float, n_resamples: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Percentile interval of ``statistic(*samples)`` over stratified resamples: each sample (``[..., runs]``,
    batch axes first) resampled along its last axis, independently of the others (SciPy's ``paired=False``).

    A sample of one run is held fixed (SciPy resamples only samples of two or more; one run resampled is itself);
    with no sample left to resample the interval is the statistic itself.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples!r}")
    moving = [i for i, s in enumerate(samples) if s.shape[-1] > 1]
    if not moving:
        point = np.asarray(statistic(*samples), dtype=np.float64)
        return point, point.copy()

    def resampled_statistic(*resampled: np.ndarray, axis: int = -1) -> np.ndarray:
        # SciPy hands each resampled sample as [..., resamples, runs]; a fixed one is broadcast alongside
        reference = resampled[0]
        full, it = [], iter(resampled)
        for i, sample in enumerate(samples):
            if i in moving:
                full.append(next(it))
            else:
                extra = reference.ndim - sample.ndim
                held = sample.reshape(sample.shape[:-1] + (1,) * extra + sample.shape[-1:])
                full.append(np.broadcast_to(held, reference.shape[:-1] + sample.shape[-1:]))
        return statistic(*full)

    from scipy import stats  # here, not at the top: `import flock_torchrl.metrics` (training, flock-eval) stays light

    per_resample = sum(samples[i].size for i in moving)
    result = stats.bootstrap(
        [samples[i] for i in moving], resampled_statistic, n_resamples=n_resamples, confidence_level=confidence,
        method="percentile", vectorized=True, paired=False, axis=-1, batch=max(1, _RESAMPLED_ELEMENTS // per_resample),
        rng=np.random.default_rng(seed),
    )
    return np.asarray(result.confidence_interval.low), np.asarray(result.confidence_interval.high)


def _within(lowest, highest, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    """``values`` clipped to ``[lowest, highest]``: the range they lie in mathematically (an IQM of resampled runs
    between the lowest and the highest run, a probability in [0, 1]), restored where a mean's rounding left it by
    one ulp (three runs of ``x`` average to a hair above ``x``)."""
    return tuple(np.clip(v, lowest, highest) for v in values)


def _one_task(scores: ArrayLike) -> np.ndarray:
    array = np.asarray(scores, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError(f"a task's scores must be 1-D (one per run), got shape {array.shape}")
    return array[~np.isnan(array)]


def _tasks(scores: Scores) -> list[np.ndarray]:
    """One task's scores (1-D) or a sequence of tasks' scores, as a list of 1-D arrays without NaN."""
    if isinstance(scores, (list, tuple)) and scores and all(np.ndim(s) == 1 for s in scores):
        return [_one_task(s) for s in scores]
    return [_one_task(scores)]


def _paired_tasks(x: Scores, y: Scores, higher_is_better: bool) -> tuple[list[np.ndarray], list[np.ndarray]]:
    x_tasks, y_tasks = _tasks(x), _tasks(y)
    if len(x_tasks) != len(y_tasks):
        raise ValueError(f"x has {len(x_tasks)} tasks and y {len(y_tasks)}: they must be scored on the same tasks")
    if not higher_is_better:  # P(X < Y) is P(-X > -Y), ties still counted a half
        x_tasks, y_tasks = [-t for t in x_tasks], [-t for t in y_tasks]
    return x_tasks, y_tasks


def _curve_tasks(scores: ArrayLike | Sequence[ArrayLike]) -> list[np.ndarray]:
    if isinstance(scores, (list, tuple)) and scores and all(np.ndim(s) == 2 for s in scores):
        tasks = [np.asarray(s, dtype=np.float64) for s in scores]
    else:
        tasks = [np.asarray(scores, dtype=np.float64)]
    if any(t.ndim != 2 for t in tasks) or len({t.shape[1] for t in tasks}) != 1:
        raise ValueError(f"curves must be [runs, steps] arrays over the same steps, got shapes "
                         f"{[t.shape for t in tasks]}")
    return tasks
