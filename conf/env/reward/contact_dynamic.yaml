# env/reward=contact_dynamic: the contact preset with a 0.5 s look-ahead, the recipe of the shipped dynamic
# PER-MADDPG policy: moving obstacles close in faster, so R^o warns earlier (docs/reward_design.md §8).
# The default of env=dynamic.
defaults:
  - contact
  - _self_
obstacle_lookahead: 0.5
