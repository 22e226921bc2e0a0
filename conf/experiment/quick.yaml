# @package _global_
# Minutes: enough to see learning start on the free scenario.
train:
  episodes: 6000
  eval_every: 1000
  eval_episodes: 50
  eval_seed: 1000          # (ours) in-training evaluation episodes; flock-eval uses eval.seed (123)
  checkpoint_every: 1000
  keep_checkpoints: 2
  save_buffer: true
  save_best: true         # (ours) checkpoints/best.pt: the policy of the highest in-training eval return
  figure_every: 3000
  progress: true
