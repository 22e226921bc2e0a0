# Scenario 'static' (paper §V.B.2).
defaults:
  - _base
  - _self_
scenario: static
