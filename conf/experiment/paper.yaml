# @package _global_
# The paper's run: 60,000 episodes of 60 steps (3.6 M transitions, 35,385 update rounds after learning starts).
train:
  episodes: 60000
  eval_every: 2000        # (ours) episodes between evaluations
  eval_episodes: 100
  eval_seed: 1000          # (ours) in-training evaluation episodes; flock-eval uses eval.seed (123)
  checkpoint_every: 5000  # (ours) each last.pt holds the 1 GB buffer (~3 s to write); 12 saves cost ~0.6 min
  keep_checkpoints: 3
  save_buffer: true
  save_best: true         # (ours) checkpoints/best.pt: the policy of the highest in-training eval return
  figure_every: 10000
  progress: true
