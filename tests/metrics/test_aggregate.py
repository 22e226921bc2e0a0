"""flock_torchrl.metrics.aggregate against references computed independently: IQMs by hand and against
scipy.stats.trim_mean, the probability of improvement against Mann-Whitney U / (n m), bootstrap intervals against
the exact bootstrap distribution (every resample enumerated) and against scipy.stats.bootstrap called directly;
determinism, the range property, the held-fixed single run, NaN runs, curves."""
from __future__ import annotations

import doctest
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from flock_torchrl.metrics import aggregate
from flock_torchrl.metrics.aggregate import (
    Interval, iqm, iqm_curve, iqm_interval, probability_of_improvement, probability_of_improvement_interval,
)

RESAMPLES = 10_000


# --------------------------------------------------------------------------- exact bootstrap distributions
def _exact_distribution(statistic, samples: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    """Every stratified resample (each sample's runs drawn with replacement, samples independently), equally
    likely: the statistic's values, sorted, and their cumulative probabilities."""
    per_sample = [list(itertools.product(s, repeat=len(s))) for s in samples]
    values = np.sort([statistic(*(np.array(r) for r in combo)) for combo in itertools.product(*per_sample)])
    return values, np.arange(1, values.size + 1) / values.size


def _quantile(values: np.ndarray, cdf: np.ndarray, level: float) -> float:
    """The exact distribution's ``level`` quantile: the smallest value whose CDF reaches it."""
    return float(values[np.searchsorted(cdf, level - 1e-12)])


def _assert_bounds_match_exact(interval: Interval, values: np.ndarray, cdf: np.ndarray) -> None:
    """The Monte-Carlo percentile bounds lie between the exact quantiles 1.5%-3.5% (low) and 96.5%-98.5% (high):
    with 10,000 resamples the sampled 2.5% level is off by 0.16% (one standard deviation), so 1% is 6 of them."""
    assert _quantile(values, cdf, 0.015) <= interval.low <= _quantile(values, cdf, 0.035)
    assert _quantile(values, cdf, 0.965) <= interval.high <= _quantile(values, cdf, 0.985)


def _middle_mean(x: np.ndarray) -> float:
    """The IQM by its definition, written out: sort, cut int(n/4) from each end, average the rest."""
    x, cut = np.sort(x), int(len(x) / 4)
    return float(np.mean(x[cut:len(x) - cut]))


# --------------------------------------------------------------------------- IQM
@pytest.mark.parametrize(("scores", "expected"), [
    ([7.0], 7.0),
    ([1.0, 3.0], 2.0),  # two or three runs: nothing is cut
    ([3.0, 1.0, 2.0], 2.0),
    ([0.0, 1.0, 2.0, 100.0], 1.5),  # four: the middle two
    ([5.0, 1.0, 4.0, 2.0, 3.0], 3.0),  # five: one cut each end, mean of 2, 3, 4
    ([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], 4.5),  # eight: two cut each end, mean of 3..6
])
def test_iqm_by_hand(scores, expected):
    assert float(iqm(scores)) == pytest.approx(expected)
    assert iqm_interval(scores).value == pytest.approx(expected)


@pytest.mark.parametrize("n", range(1, 13))
def test_iqm_is_scipy_trim_mean(n):
    x = np.random.default_rng(n).normal(size=(4, n))
    np.testing.assert_allclose(iqm(x), stats.trim_mean(x, 0.25, axis=-1))
    np.testing.assert_allclose(iqm(x.T, axis=0), stats.trim_mean(x, 0.25, axis=-1))


# --------------------------------------------------------------------------- probability of improvement
def test_probability_of_improvement_by_hand():
    # pairs (x, y): 1 vs 2, 2: 0 + 0; 2 vs 2, 2: .5 + .5; 3 vs 2, 2: 1 + 1 -> 3 / 6
    assert probability_of_improvement([1.0, 2.0, 3.0], [2.0, 2.0]) == 0.5
    assert probability_of_improvement([3.0], [1.0, 2.0]) == 1.0
    assert probability_of_improvement([0.0, 0.0], [1.0]) == 0.0
    assert probability_of_improvement([1.0, 1.0], [1.0]) == 0.5  # all ties
    # two tasks: P = 1 on the first, 0.25 on the second ([0, 1] vs [1, 1]: 0 + 0 + .5 + .5 of 4); the mean
    assert probability_of_improvement([[3.0], [0.0, 1.0]], [[1.0, 2.0], [1.0, 1.0]]) == pytest.approx(0.625)


@pytest.mark.parametrize("seed", range(5))
def test_probability_of_improvement_is_mann_whitney_u_over_n_m(seed):
    gen = np.random.default_rng(seed)
    x, y = gen.integers(0, 4, size=5).astype(float), gen.integers(0, 4, size=7).astype(float)  # with ties
    u = stats.mannwhitneyu(x, y).statistic
    assert probability_of_improvement(x, y) == pytest.approx(u / (x.size * y.size))


def test_lower_is_better_reads_p_x_below_y():
    x, y = [0.0, 1.0, 1.0, 4.0], [1.0, 2.0, 3.0]  # contact counts
    lower = probability_of_improvement(x, y, higher_is_better=False)
    # [x < y] + .5 [x == y] over the 12 pairs: 0 -> 3, 1 -> .5 + 1 + 1 (twice), 4 -> 0: 8 / 12
    assert lower == pytest.approx(8 / 12)
    assert lower == pytest.approx(probability_of_improvement(y, x))
    assert lower == pytest.approx(1 - probability_of_improvement(x, y))


# --------------------------------------------------------------------------- bootstrap intervals
def test_iqm_interval_matches_the_exact_bootstrap_distribution_of_one_task():
    x = [0.0, 0.1, 0.5, 0.6, 1.0]  # 5^5 = 3125 equally likely resamples
    values, cdf = _exact_distribution(lambda r: _middle_mean(r), [x])
    interval = iqm_interval(x, n_resamples=RESAMPLES)
    _assert_bounds_match_exact(interval, values, cdf)
    assert 0.0 < interval.low < 0.2 and 0.8 < interval.high < 1.0  # an interior interval, not [min, max]


def test_iqm_interval_is_stratified_by_task():
    # every resample keeps each task's count: two runs of task A (0.0 or 0.2) and three of B (0.7, 0.9 or 1.0)
    a, b = [0.0, 0.2], [0.7, 0.9, 1.0]
    values, cdf = _exact_distribution(lambda ra, rb: _middle_mean(np.concatenate([ra, rb])), [a, b])
    interval = iqm_interval([a, b], n_resamples=RESAMPLES)
    _assert_bounds_match_exact(interval, values, cdf)
    # pooling the five runs and resampling them together (no strata) gives a wider interval: zeros can fill it
    pooled = iqm_interval(a + b, n_resamples=RESAMPLES)
    assert pooled.value == interval.value and pooled.low < interval.low - 0.1


def test_strata_that_cannot_vary_give_no_interval():
    # task A always resamples to [0, 0], task B to [1, 1, 1]: every resample's IQM is mean(0, 1, 1)
    assert iqm_interval([[0.0, 0.0], [1.0, 1.0, 1.0]]) == Interval(2 / 3, 2 / 3, 2 / 3, 5)


def test_a_task_with_one_run_is_held_fixed():
    # one run resampled is itself: the exact distribution holds it while the other task's three runs vary
    a, b = [0.9], [0.0, 0.5, 1.0]
    values, cdf = _exact_distribution(lambda ra, rb: _middle_mean(np.concatenate([ra, rb])), [a, b])
    _assert_bounds_match_exact(iqm_interval([a, b], n_resamples=RESAMPLES), values, cdf)
    assert iqm_interval([0.3]) == Interval(0.3, 0.3, 0.3, 1)
    assert probability_of_improvement_interval([0.3], [0.1]) == Interval(1.0, 1.0, 1.0, 2)


def test_probability_of_improvement_interval_matches_the_exact_bootstrap_distribution():
    x, y = [0.2, 0.6, 0.9], [0.1, 0.5, 0.7]  # 27 x 27 resamples, X's and Y's independently
    values, cdf = _exact_distribution(lambda rx, ry: float(np.mean((rx[:, None] > ry) + 0.5 * (rx[:, None] == ry))),
                                      [x, y])
    interval = probability_of_improvement_interval(x, y, n_resamples=RESAMPLES)
    assert interval.value == pytest.approx(stats.mannwhitneyu(x, y).statistic / 9) and interval.n == 6
    _assert_bounds_match_exact(interval, values, cdf)


def test_one_task_interval_is_scipys_percentile_bootstrap_of_trim_mean():
    x = np.random.default_rng(7).random(6)
    for seed in (0, 1):
        direct = stats.bootstrap((x,), lambda s, axis=-1: stats.trim_mean(s, 0.25, axis=axis), n_resamples=2000,
                                 method="percentile", rng=np.random.default_rng(seed)).confidence_interval
        interval = iqm_interval(x, n_resamples=2000, seed=seed)
        assert (interval.low, interval.high) == pytest.approx((direct.low, direct.high), abs=1e-12)


def test_intervals_are_deterministic_and_follow_the_seed():
    x, y = [0.1, 0.4, 0.5, 0.8, 0.9], [0.0, 0.3, 0.35, 0.6]
    assert iqm_interval(x) == iqm_interval(x)
    assert probability_of_improvement_interval(x, y) == probability_of_improvement_interval(x, y)
    spread = np.random.default_rng(0).random(12)  # many distinct resample values: another seed, another interval
    assert iqm_interval(spread, n_resamples=200, seed=1) != iqm_interval(spread, n_resamples=200, seed=2)


def test_nan_runs_are_left_out_and_counted_out():
    assert iqm_interval([0.2, np.nan, 0.4, 0.6]) == iqm_interval([0.2, 0.4, 0.6])
    assert iqm_interval([0.2, np.nan, 0.4]).n == 2
    empty = iqm_interval([np.nan, np.nan])
    assert empty.n == 0 and np.isnan([empty.value, empty.low, empty.high]).all()
    assert np.isnan(probability_of_improvement_interval([np.nan], [1.0]).value)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="1-D"):
        iqm_interval(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement([[1.0], [2.0]], [[1.0]])
    with pytest.raises(ValueError, match="confidence"):
        iqm_interval([1.0, 2.0], confidence=95)


# --------------------------------------------------------------------------- the range property
_scores = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=9)
_counts = st.lists(st.integers(0, 40).map(float), min_size=1, max_size=9)


@settings(max_examples=40, deadline=None)
@given(tasks=st.lists(_scores, min_size=1, max_size=3), seed=st.integers(0, 2**16))
def test_success_intervals_stay_in_the_unit_interval_and_between_the_runs(tasks, seed):
    interval = iqm_interval(tasks, n_resamples=500, seed=seed)
    runs = np.concatenate(tasks)
    assert 0.0 <= runs.min() <= interval.low <= interval.high <= runs.max() <= 1.0


@settings(max_examples=40, deadline=None)
@given(counts=_counts, seed=st.integers(0, 2**16))
def test_contact_count_intervals_stay_non_negative(counts, seed):
    interval = iqm_interval(counts, n_resamples=500, seed=seed)
    assert 0.0 <= min(counts) <= interval.low <= interval.high <= max(counts)


@settings(max_examples=40, deadline=None)
@given(x=_counts, y=_counts, seed=st.integers(0, 2**16), higher=st.booleans())
def test_probability_of_improvement_intervals_stay_in_the_unit_interval(x, y, seed, higher):
    interval = probability_of_improvement_interval(x, y, higher_is_better=higher, n_resamples=500, seed=seed)
    assert 0.0 <= interval.low <= interval.high <= 1.0 and 0.0 <= interval.value <= 1.0


# --------------------------------------------------------------------------- curves
def test_a_curve_is_the_interval_at_every_step():
    gen = np.random.default_rng(3)
    curves = gen.random((5, 40))
    curves[4, 25:] = np.nan  # a run still going: it has not reached the last 15 steps
    curves[3, 30:] = np.nan
    curve = iqm_curve(curves)
    assert curve.n.tolist() == [5] * 25 + [4] * 5 + [3] * 10
    for step in (0, 24, 25, 29, 30, 39):
        column = iqm_interval(curves[:, step])
        assert (curve.value[step], curve.low[step], curve.high[step]) == (column.value, column.low, column.high)
    assert (0.0 <= curve.low).all() and (curve.high <= 1.0).all()


def test_a_curve_over_tasks_is_stratified_and_nan_where_nobody_is():
    a, b = np.array([[0.0, 0.0, np.nan]]), np.array([[1.0, 1.0, np.nan], [1.0, 0.5, np.nan]])
    curve = iqm_curve([a, b])
    assert curve.n.tolist() == [3, 3, 0] and np.isnan([curve.value[2], curve.low[2], curve.high[2]]).all()
    column = iqm_interval([a[:, 1], b[:, 1]])
    assert (curve.value[1], curve.low[1], curve.high[1]) == (column.value, column.low, column.high)
    # step 0: task A is one run (held), B's two runs are both 1.0: no interval
    assert curve.low[0] == curve.high[0] == curve.value[0] == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="same steps"):
        iqm_curve([np.zeros((2, 3)), np.zeros((2, 4))])


def test_the_docstring_examples_hold():
    assert doctest.testmod(aggregate, raise_on_error=False).failed == 0
