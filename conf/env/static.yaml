# Scenario 'static' (paper §V.B.2): five fixed obstacles. Every simulator default (and the reason for it) is in
# flock_torchrl/envs/config.py (FlockingConfig); this file chooses the scenario and its reward preset: firm, the main
# job's (the shipped static PER-MADDPG policy was trained with env/reward=contact experiment=paper).
defaults:
  - reward: firm           # env/reward=paper | tuned | contact | firm
  - _self_
scenario: static
