# env/reward=tuned: eq. (12)-(17) with safety margins, contact costs and our R^v / R^w terms. These are
# RewardConfig's defaults (flock_torchrl/envs/config.py, with the reason for each value; docs/reward_design.md has
# the rounds that chose them), so this preset changes nothing. The default of env=free.
