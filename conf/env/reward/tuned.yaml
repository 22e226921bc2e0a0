# env/reward=tuned: eq. (12)-(17) with safety margins, contact costs and our R^v / R^w terms
# (docs/reward_design.md has the rounds that chose these values).
# Weights and constants of eq. (12)-(17): the paper gives none of them (ours). Tuned in docs/reward_design.md:
# with the paper's linear penalties starting exactly at rho_n / rho_c (margins 0, w_separation 10) the policies
# reach the target but crowd in it (CCBRR 13-20 pair-steps per episode) and lose the chain at the start
# (connectivity 0.87-0.93). The margins below make each penalty start before the violation that is counted.
w_goal: 1.0          # R^g in [-2.8, r_goal] per step: the main signal
w_separation: 20.0   # slope 20 per metre inside rho_n + margin: a 0.01 m intrusion costs 0.2 per step
w_cohesion: 10.0     # with cohesion_cap below: up to 0.5 per pair and step. Uncapped, 4 and more slowed reaching
w_obstacle: 20.0     # as for separation
w_smooth: 0.05       # R^p is up to pi per step; small so that braking at the target is not punished
w_consensus: 0.2     # (ours) R^v = -sum_j |v_i - v_j|, Olfati-Saber's velocity matching; 0 = the paper's eq. (12)
w_wall: 2.0          # (ours) R^w = -(speed the wall took away this step); without it the policies brake on the
                     # walls at full speed next to corner targets and pile up there (docs/reward_design.md)
r_goal: 1.0          # bonus per step inside rho_g; a jump from -0.125 to +1 marks arrival clearly
# The paper's r_avoid / r_comm / r_obstacle are positive constants paid per safe pair on every step.
# Multiplied by the weights above they add a constant offset per step (e.g. 0.05 x 10 x 7 pairs = 3.5 with
# 5 obstacles) that dwarfs the goal term's signal in the returns; kept tiny so they only mark the safe side.
r_avoid: 0.001
r_comm: 0.01
r_obstacle: 0.001
# Margins (metres) added to the safety distances inside the reward only; the metrics use the bare rho's.
# 0 everywhere is the paper's eq. (14)-(16) exactly.
separation_margin: 0.025   # the largest that lets 3 robots fit within rho_g of a corner target without
                           # penalty: in a quarter disk of radius 0.125 the closest of 3 points are <= 0.125 apart
cohesion_margin: 0.02      # robots aim for <= 0.18 apart, so drift does not break the 0.2 chain
obstacle_margin: 0.025     # as for separation; 0.05 squeezed the free space near targets with an obstacle
                           # close by, and robots then sat inside each other's rho_n (docs/reward_design.md)
collision_cost: 0.05       # (ours) extra R^s cost of a pair inside the bare rho_n (what CCBRR counts): x w_separation
                           # = 1 per pair-step, about the goal bonus that a shallow collision otherwise buys
obstacle_collision_cost: 0.05  # (ours) the same for R^o and the bare rho_o (CCBRO)
cohesion_cap: 0.05         # (ours) bound on one pair's R^c penalty, in metres of excess (null = eq. 15): a scattered
                           # flock early in training costs at most 0.5 per pair, so w_cohesion 10 holds the chain
                           # without drowning the goal signal
w_speed: 0.0               # (ours) R^u = -max(0, |v_i| - speed_limit), a soft speed limit; 0 = the paper's eq. (12).
                           # Capping the transit at 1 m/s did not reduce obstacle contacts (docs/reward_design.md §8)
speed_limit: 2.0           # (ours) m/s where R^u starts
obstacle_lookahead: 0.0    # (ours) seconds: R^o's linear penalty acts on the closest approach within this
                           # horizon at the current relative velocity; 0 = eq. (16). The shipped static / dynamic
                           # PER-MADDPG policies use 0.3 / 0.5 with collision costs 0.15 / 0.3; not the default
                           # because they learn more slowly (docs/reward_design.md §8)
