# training config of static_per_maddpg_n6.pt; trained for 14000 episodes
# command: flock-train experiment=paper env=static env/reward=contact model=deepsets env.n_robots=6 algorithm.batch_size=512 train.episodes=24000 seed=0 algorithm.actor_lr=0.003 algorithm.critic_lr=0.003 algorithm.lr_final_fraction=0.1 env.reward.obstacle_collision_cost=0.6
seed: 0
device: cpu
resume: null
checkpoint: null
policy: maddpg
num_threads: 1
experiment_name: per_maddpg_static
env:
  num_envs: 100
  scenario: static
  n_robots: 6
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
  goal_spacing: 0.125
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
  obstacle_order: nearest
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
    collision_cost: 0.15
    obstacle_collision_cost: 0.6
    cohesion_cap: 0.05
    w_speed: 0.0
    speed_limit: 2.0
    obstacle_lookahead: 0.5
algorithm:
  name: per_maddpg
  gamma: 0.95
  tau: 0.01
  actor_lr: 0.003
  critic_lr: 0.003
  lr_final_fraction: 0.1
  batch_size: 512
  update_every: 100
  learning_starts: 61440
  max_grad_norm: 0.5
  fused_adam: true
  actor_regularization: 0.01
  sample_per_agent: true
  parameter_sharing: true
  update_mode: sequential
  noise:
    sigma_init: 1.0
    sigma_end: 0.05
    anneal_fraction: 0.8
model:
  name: deepsets
  actor:
    depth: 2
    num_cells: 64
    activation: relu
  critic:
    depth: 2
    num_cells: 64
    activation: relu
  set_encoder:
    depth: 1
    num_cells: 64
    pooling: mean_max
replay:
  name: rank
  capacity: 1000000
  prioritized: true
  beta_final: 1.0
  sampler:
    _target_: flock_torchrl.replay.RankBasedSampler
    max_capacity: 1000000
    alpha: 0.7
    beta: 0.5
    eps: 1.0e-06
    reduction: max
    normalize_by: batch
    rerank_every: 100
logger:
  backend: tensorboard
train:
  episodes: 24000
  eval_every: 2000
  eval_episodes: 1000
  checkpoint_every: 2000
  keep_checkpoints: 12
  figure_every: 10000
  eval_seed: 1000
  save_buffer: false
  save_best: true
  best_by: bar
  progress: true
eval:
  episodes: 200
  seed: 123
  num_envs: 200
  gif: true
  output_dir: null
