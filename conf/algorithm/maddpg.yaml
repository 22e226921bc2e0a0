# @package _global_
# MADDPG (Lowe et al. 2017) with uniform replay: the paper's baseline.
defaults:
  - _maddpg_base@algorithm
  - override /replay: uniform
  - _self_
algorithm:
  name: maddpg
  sample_per_agent: true   # same update schedule as PER-MADDPG, so that only the replay differs
