# env/reward=paper: eq. (12)-(17) exactly. Every safety margin, contact cost and term of ours is 0 and R^c is
# uncapped, so each penalty starts at the bare rho_n / rho_c / rho_o as in the paper. The paper gives no weights:
# these are the first ones we trained with (docs/history/reward_rounds.md §1, "the paper reward"); r_* and w_goal /
# w_smooth are the tuned defaults (RewardConfig). Only the differences from those defaults are listed.
w_separation: 10.0
w_cohesion: 1.0
w_obstacle: 10.0
w_consensus: 0.0
w_wall: 0.0
separation_margin: 0.0
cohesion_margin: 0.0
obstacle_margin: 0.0
collision_cost: 0.0
obstacle_collision_cost: 0.0
cohesion_cap: null
