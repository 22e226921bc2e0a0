# @package _global_
# PER-MADDPG (paper Algorithm 1): MADDPG with the rank-based prioritized replay.
defaults:
  - _maddpg_base@algorithm
  - override /replay: rank
  - _self_
algorithm:
  name: per_maddpg
  sample_per_agent: true   # Algorithm 1: each robot draws its own prioritized sample and updates its priorities
