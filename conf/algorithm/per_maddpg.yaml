# @package _global_
# PER-MADDPG (paper Algorithm 1): MADDPG with the rank-based prioritized replay. Every algorithm setting (and the
# reason for it) is in flock_torchrl/config/maddpg.py (MADDPGConfig).
defaults:
  - override /replay: rank
  - _self_
algorithm:
  name: per_maddpg
