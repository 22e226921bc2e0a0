"""The rank law P(k) ∝ k^-α, its exact inverse CDF and the importance weights."""
from __future__ import annotations

import pytest
import torch
from _replay_stats import chi2_critical, chi2_statistic

from flock_torchrl.replay import PowerLawRanks, _compiled


def _reference_probabilities(alpha: float, size: int) -> torch.Tensor:
    weights = torch.arange(1, size + 1, dtype=torch.float64).pow(-alpha)
    return weights / weights.sum()


@pytest.mark.parametrize("alpha", [0.0, 0.7, 1.0, 2.5])
def test_probabilities_are_the_normalized_power_law(alpha: float) -> None:
    law = PowerLawRanks(alpha, max_size=5000)
    law.cdf(5000)  # grow the cache first: smaller sizes must read a prefix of it
    for size in (1, 7, 5000):
        torch.testing.assert_close(law.probabilities(size), _reference_probabilities(alpha, size))


def test_top_rank_probability_at_one_million() -> None:
    """The rank law: P(rank 1) ≈ 0.005 at S = 1e6, α = 0.7 -- about 5 draws per batch of 1024."""
    law = PowerLawRanks(0.7, max_size=1_000_000)
    p_top = law.top_probability(1_000_000)
    total = torch.arange(1, 1_000_001, dtype=torch.float64).pow(-0.7).sum().item()
    assert p_top == pytest.approx(1.0 / total, rel=1e-12)
    assert p_top == pytest.approx(0.00482, abs=1e-5)
    assert 1024 * p_top > 4.9


def test_batch_of_1024_draws_rank_one_as_often_as_the_law_says() -> None:
    """Stratified inversion of the exact CDF: ~4.94 rank-1 draws per batch, never just one."""
    law = PowerLawRanks(0.7, max_size=1_000_000)
    gen = torch.Generator().manual_seed(0)
    counts = torch.tensor(
        [(law.sample(1_000_000, 1024, gen) == 0).sum().item() for _ in range(200)], dtype=torch.float64
    )
    expected = 1024 * law.top_probability(1_000_000)
    assert counts.min() >= 4  # the 'K equal segments' scheme would give exactly 1
    assert counts.mean().item() == pytest.approx(expected, abs=0.15)


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.7, 1.0, 1.0 + 1e-13, 1.6, 4.0])
@pytest.mark.parametrize("size", [1, 3, 4096, 4097, 300_000])
@pytest.mark.parametrize("exact_head", [2, 4096])
def test_inverse_is_the_right_binary_search(alpha: float, size: int, exact_head: int) -> None:
    """Binary search in the head, a walk from the closed form beyond it: the very same ranks as
    torch.searchsorted, at the edges of the CDF too."""
    law = PowerLawRanks(alpha, max_size=300_000, exact_head=exact_head)
    cdf = law.cdf(size)
    gen = torch.Generator().manual_seed(1)
    mass = torch.rand(20_000, dtype=torch.float64, generator=gen) * cdf[-1]
    edges = torch.cat([cdf[:50], cdf[-50:], cdf[-1:] * (1 - 1e-16), torch.zeros(1)])
    mass = torch.cat([mass, edges, torch.nextafter(edges, torch.zeros_like(edges))])
    expected = torch.searchsorted(cdf, mass, right=True).clamp(max=size - 1)
    assert torch.equal(law.invert(mass, size), expected)


@pytest.mark.parametrize("alpha", [0.3, 0.7, 1.0])
def test_closed_form_starts_within_a_rank_of_almost_every_draw(alpha: float) -> None:
    """The closed form is not a disguised binary search: beyond the head it lands within one rank of the answer
    for > 99.9% of draws, so the walk on the cached CDF is a step or two."""
    size = 1_000_000
    law = PowerLawRanks(alpha, max_size=size)
    cdf = law.cdf(size)
    constant = law._tail_constant(cdf.numpy())
    mass = torch.rand(20_000, dtype=torch.float64, generator=torch.Generator().manual_seed(8))
    mass = cdf[4096] + mass * (cdf[-1] - cdf[4096])
    exact = torch.searchsorted(cdf, mass, right=True)
    estimate = torch.tensor([_compiled.tail_estimate(m, alpha, constant) for m in mass.tolist()])
    assert ((estimate.floor() - exact).abs() <= 1).double().mean() > 0.999


def test_rank_frequencies_match_the_law_chi_square() -> None:
    """1e5 draws over S = 50 ranks: Pearson's χ² below the 0.999 quantile of χ²(49).

    Stratification makes the counts less variable than multinomial ones, so the test can only be
    conservative; a wrong law (α off by 0.1, or equal segments) gives a statistic in the thousands.
    """
    size, draws = 50, 100 * 1024
    law = PowerLawRanks(0.7, max_size=size)
    gen = torch.Generator().manual_seed(2)
    ranks = torch.cat([law.sample(size, 1024, gen) for _ in range(draws // 1024)])
    observed = torch.bincount(ranks, minlength=size)
    expected = law.probabilities(size) * draws
    assert chi2_statistic(observed, expected) < chi2_critical(size - 1)
    wrong = _reference_probabilities(0.6, size) * draws
    assert chi2_statistic(observed, wrong) > 10 * chi2_critical(size - 1)


def test_deep_rank_frequencies_match_the_law_in_log_bins() -> None:
    """At S = 1e5 (closed-form start from rank 2 on) 40 log-spaced rank bins get the law's mass."""
    size, draws = 100_000, 200 * 1024
    law = PowerLawRanks(0.7, max_size=size, exact_head=2)
    gen = torch.Generator().manual_seed(3)
    ranks = torch.cat([law.sample(size, 1024, gen) for _ in range(draws // 1024)])
    edges = torch.unique(torch.logspace(0, 5, 41).long().clamp(max=size)) - 1
    bins = torch.bucketize(ranks, edges[1:], right=True)
    observed = torch.bincount(bins, minlength=edges.numel())
    cdf = law.cdf(size)
    mass = torch.diff(torch.cat([cdf.new_zeros(1), cdf[edges[1:] - 1], cdf[-1:]]))
    expected = mass / cdf[-1] * draws
    dof = observed.numel() - 1
    assert chi2_statistic(observed, expected) < chi2_critical(dof)


def test_alpha_zero_is_uniform() -> None:
    law = PowerLawRanks(0.0, max_size=64)
    gen = torch.Generator().manual_seed(4)
    ranks = torch.cat([law.sample(64, 1024, gen) for _ in range(50)])
    counts = torch.bincount(ranks, minlength=64)
    # 1024 stratified uniforms over 64 equal ranks: exactly 16 each per batch.
    assert torch.equal(counts, torch.full((64,), 50 * 16))
    assert torch.equal(law.importance_weights(ranks, 64, beta=1.0), torch.ones(ranks.numel(), dtype=torch.float64))
    assert torch.equal(law.importance_weights(ranks, 64, 1.0, "global"), torch.ones(ranks.numel(), dtype=torch.float64))


@pytest.mark.parametrize("normalize_by", ["batch", "global"])
@pytest.mark.parametrize("alpha,beta", [(0.7, 0.5), (0.7, 1.0), (1.3, 0.4)])
def test_importance_weights_equal_the_formula(alpha: float, beta: float, normalize_by: str) -> None:
    size = 1000
    law = PowerLawRanks(alpha, max_size=size)
    ranks = law.sample(size, 256, torch.Generator().manual_seed(5))
    p = _reference_probabilities(alpha, size)
    raw = (size * p[ranks]) ** -beta
    reference = raw.max() if normalize_by == "batch" else (size * p[-1]) ** -beta
    weights = law.importance_weights(ranks, size, beta, normalize_by)
    torch.testing.assert_close(weights, raw / reference)
    assert weights.max() <= 1.0
    # NumPy ranks (the sampler's) give the same weights, and the paper's closed form (rank / rank_ref)^(αβ) too.
    torch.testing.assert_close(torch.from_numpy(law.importance_weights(ranks.numpy(), size, beta, normalize_by)), weights)
    rank_ref = ranks.max() + 1.0 if normalize_by == "batch" else float(size)
    torch.testing.assert_close(weights, ((ranks + 1.0).double() / rank_ref) ** (alpha * beta))


def test_sampled_batch_is_shuffled() -> None:
    """Stratified draws come out in random order, not sorted by rank."""
    law = PowerLawRanks(0.7, max_size=10_000)
    ranks = law.sample(10_000, 1024, torch.Generator().manual_seed(6))
    assert not torch.equal(ranks, ranks.sort().values)
    assert not torch.equal(ranks, ranks.sort(descending=True).values)


def test_alpha_change_drops_the_cache() -> None:
    law = PowerLawRanks(0.7, max_size=100)
    law.cdf(100)
    law.alpha = 1.2
    torch.testing.assert_close(law.probabilities(100), _reference_probabilities(1.2, 100))


def test_bad_arguments_raise() -> None:
    law = PowerLawRanks(0.7, max_size=10)
    with pytest.raises(ValueError, match="size=11"):
        law.cdf(11)
    with pytest.raises(ValueError, match="batch_size=0"):
        law.sample(10, 0)
    with pytest.raises(ValueError, match="alpha=-0.5"):
        PowerLawRanks(-0.5, max_size=10)
    with pytest.raises(ValueError, match="max_size=0"):
        PowerLawRanks(0.7, max_size=0)
    with pytest.raises(ValueError, match="exact_head=1"):
        PowerLawRanks(0.7, max_size=10, exact_head=1)
    with pytest.raises(ValueError, match="normalize_by='max'"):
        law.importance_weights(torch.zeros(2, dtype=torch.long), 10, 0.5, "max")
