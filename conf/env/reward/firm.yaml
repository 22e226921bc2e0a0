# env/reward=firm (ours): the contact preset with firmer contact costs, the default of env=static and the reward of
# the main job. With contact's 0.15 / 0.3, runs of the main recipe differed by seed more in robot-robot and obstacle
# contacts than in success; a pair inside the bare rho_n costs 0.4 (8x the tuned preset), one inside rho_o 0.6
# (12x) (docs/results.md, "The main job's recipe"). Only the differences from the tuned defaults (RewardConfig) are
# listed.
collision_cost: 0.4
obstacle_collision_cost: 0.6
obstacle_lookahead: 0.5
