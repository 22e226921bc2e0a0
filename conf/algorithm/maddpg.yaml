# @package _global_
# MADDPG (Lowe et al. 2017) with uniform replay: the paper's baseline. Every algorithm setting (and the reason for
# it) is in flock_torchrl/config/maddpg.py (MADDPGConfig); PER-MADDPG and MADDPG share them, so that only the
# replay differs.
defaults:
  - override /replay: uniform
  - _self_
algorithm:
  name: maddpg
