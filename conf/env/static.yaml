# Scenario 'static' (paper §V.B.2). Its reward is the recipe of the shipped static PER-MADDPG policy.
defaults:
  - _base
  - override reward: contact
  - _self_
scenario: static
