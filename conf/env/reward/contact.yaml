# env/reward=contact: the tuned reward with the contact costs of the shipped static and dynamic PER-MADDPG policies.
# A pair inside the bare rho_n or rho_o costs 3x / 6x the tuned preset, and R^o's penalty acts on the closest
# approach within 0.5 s at the current relative velocity. With these, obstacle contacts fell below the Olfati-Saber
# controller's on both scenarios; on static a 0.3 s look-ahead left them at its level (docs/history/reward_rounds.md §8-§10).
# The default of env=static and env=dynamic. Only the differences from the tuned defaults (RewardConfig) are listed.
collision_cost: 0.15
obstacle_collision_cost: 0.3
obstacle_lookahead: 0.5
