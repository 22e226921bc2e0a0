# Scenario 'free' (paper §V.B.1): no obstacles. Every simulator default (and the reason for it) is in
# flock_torchrl/envs/config.py (FlockingConfig); this file chooses the scenario and its reward preset.
defaults:
  - reward: tuned          # env/reward=paper | tuned | contact
  - _self_
scenario: free
