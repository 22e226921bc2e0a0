# Scenario 'dynamic' (paper §V.B.3). Its reward is the recipe of the shipped dynamic PER-MADDPG policy.
defaults:
  - _base
  - override reward: contact_dynamic
  - _self_
scenario: dynamic
