# Scenario 'dynamic' (paper §V.B.3): five moving obstacles. Every simulator default (and the reason for it) is in
# flock_torchrl/envs/config.py (FlockingConfig); this file chooses the scenario and its reward preset, the recipe of
# the shipped dynamic PER-MADDPG policy.
defaults:
  - reward: contact        # env/reward=paper | tuned | contact | firm
  - _self_
scenario: dynamic
