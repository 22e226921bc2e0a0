# Scenario 'dynamic' (paper §V.B.3).
defaults:
  - _base
  - _self_
scenario: dynamic
