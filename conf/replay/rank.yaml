# Rank-based prioritized replay (paper §IV.A.2, eq. 8-11).
defaults:
  # RankBasedSampler's own arguments and defaults (alpha 0.7, beta 0.5, eps 1e-6 as in Schaul et al. 2016,
  # reduction, normalize_by, rerank_every): derived from its signature (flock_torchrl/config/schema.py), so a
  # default lives there alone and a misspelled key fails at compose time. Override as replay.sampler.alpha=...
  - sampler: rank
  - _self_

name: rank
capacity: 1000000
prioritized: true
beta_final: 1.0            # beta anneals linearly from sampler.beta to this over training
sampler:
  max_capacity: ${..capacity}
  # reduction (max): td_error is [K, N]; only critic i's column is used in per-agent sampling.
  # normalize_by (batch): IS weights / max over the batch (paper); "global": / the weight of the lowest rank.
  # The training config's choice, not the sampler's default (1 = exact): the shipped policies were trained
  # with it. Priority updates reach the ranking every 100 update_priority calls (~33 rounds of 3 robots), so an
  # updated slot keeps its old rank for up to 99 calls; it makes the replay cost ~0.5x of exact (docs/replay.md).
  rerank_every: 100
