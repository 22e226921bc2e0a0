# Paper §III and §V.A; SPEC §2. Values the paper does not give are marked (ours).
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
reward:
  # Weights and constants of eq. (12)-(17): the paper gives none of them (ours).
  w_goal: 1.0          # R^g in [-2.8, r_goal] per step: the main signal
  w_separation: 10.0   # (rho_n - d) is at most 0.1: x10 makes a collision cost as much as ~1 unit of distance
  w_cohesion: 1.0      # (d - rho_c) grows with the gap, already on the goal term's scale
  w_obstacle: 10.0     # as for separation: (rho_o - d) is at most 0.1
  w_smooth: 0.05       # R^p is up to pi per step; small so that braking at the target is not punished
  r_goal: 1.0          # bonus per step inside rho_g; a jump from -0.125 to +1 marks arrival clearly
  # The paper's r_avoid / r_comm / r_obstacle are positive constants paid per safe pair on every step.
  # Multiplied by the weights above they add a constant offset per step (e.g. 0.05 x 10 x 7 pairs = 3.5 with
  # 5 obstacles) that dwarfs the goal term's signal in the returns; kept tiny so they only mark the safe side.
  r_avoid: 0.001
  r_comm: 0.01
  r_obstacle: 0.001
  separation_margin: 0.0
  cohesion_margin: 0.0
  obstacle_margin: 0.0
