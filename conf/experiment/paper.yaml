# @package _global_
# The paper's run: 60,000 episodes of 60 steps (3.6 M transitions, 35,385 update rounds after learning starts).
train:
  episodes: 60000
  eval_every: 2000        # (ours) episodes between evaluations
  eval_episodes: 300       # (ours) validation episodes of every in-training evaluation; best.pt is chosen on them
  eval_seed: 1000          # (ours) in-training evaluation episodes; flock-eval uses eval.seed (123)
  checkpoint_every: 5000  # (ours) each last.pt holds the 1 GB buffer (~3 s to write); 12 saves cost ~0.6 min
  keep_checkpoints: 3
  save_buffer: true
  save_best: true         # (ours) keep checkpoints/best.pt, the policy of the best in-training evaluation
  best_by: bar            # (ours) best = most quality-bar criteria met (success, CCBRR, CCBRO vs Olfati-Saber on
                          # the same episodes, connectivity), then the closest misses, then the margin, then the
                          # return; 'return' ranks by the return alone, which favoured crowded policies
  figure_every: 10000
  progress: true
