# @package _global_
# Seconds: exercises every code path (collection, updates, priorities, eval, checkpoints, logging).
env:
  num_envs: 20
algorithm:
  batch_size: 64
  learning_starts: 1200
  update_every: 100
replay:
  capacity: 10000
train:
  episodes: 80
  eval_every: 40
  eval_episodes: 8
  checkpoint_every: 40
  keep_checkpoints: 2
  figure_every: 40
eval:
  episodes: 8
  num_envs: 8
  gif: false
