# @package _global_
# The paper's run: 60,000 episodes of 60 steps (3.6 M transitions, 36,000 update rounds).
train:
  episodes: 60000
  eval_every: 2000        # (ours) episodes between evaluations
  eval_episodes: 100
  eval_seed: 1000          # (ours) in-training evaluation episodes; flock-eval uses eval.seed (123)
  checkpoint_every: 2000
  keep_checkpoints: 3
  save_buffer: true
  figure_every: 10000
  progress: true
