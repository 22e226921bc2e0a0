# Paper §III and §V.A. Values the paper does not give are marked (ours).
defaults:
  - reward: tuned        # env/reward=paper | tuned | contact | contact_dynamic
  - _self_
num_envs: 100          # (ours) 100 arenas stepped together: with update_every=100 this is one update round per env step
n_robots: 3
n_obstacles: null      # null -> the scenario's default (0 free, 5 static/dynamic)
dt: 0.1                # (ours) sampling period of eq. (1); MPE's default
max_steps: 60          # paper: 60 steps per episode, then truncated
arena_half_size: 1.0   # paper: square of side 2 centred at the origin
robot_radius: 0.05
robot_mass: 1.0
max_accel: 2.0
max_speed: 2.0
obstacle_radius: 0.05
obstacle_max_speed: 0.5   # paper: velocities uniform in (-0.5, 0.5)^2
rho_c: 0.2             # communication range
rho_n: 0.1             # robot-robot safety distance
rho_o: 0.1             # robot-obstacle safety distance
rho_p: 0.3             # (ours) obstacle perception range; the paper only requires rho_p > rho_o
rho_g: 0.125           # reward/success radius of the target
target_draw_radius: 0.1   # the target disk as drawn in the paper's figures
target_low: 0.8
target_high: 1.0
start_center: [-0.8, 0.8]   # (ours) centre of the start lattice when n_robots != 3
start_spacing: 0.15         # (ours) lattice spacing, > rho_n
spawn_clearance: 0.15       # (ours) obstacles are redrawn if closer than this to a start or the target
wall_zero_velocity: true    # (ours) robots hitting a wall lose their outward velocity
smooth_min_speed: 1.0e-6    # R^p is 0 below this speed (the angle is undefined)
obstacle_order: nearest     # (ours) obstacle blocks in the observation: nearest = perceived obstacles nearest first,
                            # so one slot learns to avoid whichever obstacle is closest; index = obstacle k in slot k
                            # (the paper's fixed layout, and FlockingConfig's default, which is what checkpoints
                            # written before this key existed were trained with). At 20k episodes nearest cut CCBRO
                            # by 15-20% at the same success (docs/reward_design.md §9)
