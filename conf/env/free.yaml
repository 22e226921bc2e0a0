# Scenario 'free' (paper §V.B.1).
defaults:
  - _base
  - _self_
scenario: free
