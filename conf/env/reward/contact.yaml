# env/reward=contact: the tuned reward with the contact costs of the shipped static PER-MADDPG policy. A pair inside
# the bare rho_n or rho_o costs 3x / 6x the tuned preset, and R^o's penalty acts on the closest approach within
# 0.3 s at the current relative velocity: with these, obstacle contacts fell below the Olfati-Saber controller's on
# static (docs/reward_design.md §8-§9). The default of env=static. Only the differences from the tuned defaults
# (RewardConfig) are listed.
collision_cost: 0.15
obstacle_collision_cost: 0.3
obstacle_lookahead: 0.3
