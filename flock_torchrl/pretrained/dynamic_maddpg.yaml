# training config of dynamic_maddpg.pt; trained for 18000 episodes
# command: flock-train experiment=paper algorithm=maddpg env=dynamic env/reward=tuned env.obstacle_order=index seed=2 train.episodes=20000 algorithm.update_mode=sequential
seed: 2
device: cpu
resume: null
checkpoint: null
policy: maddpg
num_threads: 1
experiment_name: maddpg_dynamic
env:
  scenario: dynamic
  num_envs: 100
  n_robots: 3
  n_obstacles: null
  dt: 0.1
  max_steps: 60
  arena_half_size: 1.0
  robot_radius: 0.05
  robot_mass: 1.0
  max_accel: 2.0
  max_speed: 2.0
  obstacle_radius: 0.05
  obstacle_max_speed: 0.5
  rho_c: 0.2
  rho_n: 0.1
  rho_o: 0.1
  rho_p: 0.3
  rho_g: 0.125
  target_draw_radius: 0.1
  target_low: 0.8
  target_high: 1.0
  start_center:
  - -0.8
  - 0.8
  start_spacing: 0.15
  spawn_clearance: 0.15
  wall_zero_velocity: true
  smooth_min_speed: 1.0e-06
  reward:
    w_goal: 1.0
    w_separation: 20.0
    w_cohesion: 10.0
    w_obstacle: 20.0
    w_smooth: 0.05
    w_consensus: 0.2
    w_wall: 2.0
    r_goal: 1.0
    r_avoid: 0.001
    r_comm: 0.01
    r_obstacle: 0.001
    separation_margin: 0.025
    cohesion_margin: 0.02
    obstacle_margin: 0.025
    collision_cost: 0.05
    obstacle_collision_cost: 0.05
    cohesion_cap: 0.05
algorithm:
  name: maddpg
  gamma: 0.95
  tau: 0.01
  actor_lr: 0.01
  critic_lr: 0.01
  lr_final_fraction: 1.0
  batch_size: 1024
  update_every: 100
  learning_starts: 61440
  max_grad_norm: 0.5
  fused_adam: true
  actor_regularization: 0.01
  sample_per_agent: true
  parameter_sharing: false
  noise:
    sigma_init: 1.0
    sigma_end: 0.05
    anneal_fraction: 0.8
model:
  actor:
    depth: 2
    num_cells: 64
    activation: relu
  critic:
    depth: 2
    num_cells: 64
    activation: relu
replay:
  name: uniform
  capacity: 1000000
  prioritized: false
  beta_final: null
  sampler:
    _target_: torchrl.data.replay_buffers.samplers.RandomSampler
logger:
  backend: tensorboard
train:
  episodes: 20000
  eval_every: 1000
  eval_episodes: 100
  eval_seed: 1000
  checkpoint_every: 2000
  keep_checkpoints: 10
  save_buffer: false
  save_best: true
  figure_every: 10000
  progress: false
eval:
  episodes: 200
  seed: 123
  num_envs: 200
  gif: true
  output_dir: null
