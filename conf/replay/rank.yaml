# Rank-based prioritized replay (paper §IV.A.2, eq. 8-11; SPEC §5).
name: rank
capacity: 1000000
prioritized: true
beta_final: 1.0            # beta anneals linearly from sampler.beta to this over training
sampler:
  _target_: flock_torchrl.replay.RankBasedSampler
  max_capacity: ${..capacity}
  alpha: 0.7               # Schaul et al. 2016, rank-based
  beta: 0.5
  eps: 1.0e-6
  reduction: max           # td_error is [K, N]; only critic i's column is used in per-agent sampling
  normalize_by: batch      # IS weights / max over the batch (paper); "global": / the weight of the lowest rank
  rerank_every: 100        # (ours) the ranking may lag <= 100 priority updates; 1 = exact (~3x the cost, docs/replay.md)
  exact: false
