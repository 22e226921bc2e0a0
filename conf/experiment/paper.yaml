# @package _global_
# The paper's run: 60,000 episodes of 60 steps (3.6 M transitions, 35,385 update rounds after learning starts).
# The logistics every experiment shares (eval_seed, save_buffer, save_best, best_by, progress) have their defaults
# and reasons in flock_torchrl/config/schema.py (TrainSchema).
train:
  episodes: 60000
  eval_every: 2000        # (ours) episodes between evaluations
  eval_episodes: 1000     # (ours) validation episodes of every in-training evaluation; best.pt is chosen on them
                          # (with 300, each seed's best.pt missed one criterion narrowly on test episodes)
  checkpoint_every: 5000  # (ours) each last.pt holds the 1 GB buffer (~3 s to write); 12 saves cost ~0.6 min
  keep_checkpoints: 3
  figure_every: 10000
