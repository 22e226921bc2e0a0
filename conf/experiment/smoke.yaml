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
  eval_seed: 1000          # (ours) in-training evaluation episodes; flock-eval uses eval.seed (123)
  checkpoint_every: 40
  keep_checkpoints: 2
  save_buffer: true
  save_best: true         # (ours) keep checkpoints/best.pt, the policy of the best in-training evaluation
  best_by: bar            # (ours) best = most quality-bar criteria met (success, CCBRR, CCBRO vs Olfati-Saber on
                          # the same episodes, connectivity), then the closest misses, then the margin, then the
                          # return; 'return' ranks by the return alone, which favoured crowded policies
  figure_every: 40
  progress: true
eval:
  episodes: 8
  num_envs: 8
  gif: false
