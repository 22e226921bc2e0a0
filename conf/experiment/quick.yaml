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
  save_best: true         # (ours) keep checkpoints/best.pt, the policy of the best in-training evaluation
  best_by: bar            # (ours) best = most quality-bar criteria met (success, CCBRR, CCBRO vs Olfati-Saber on
                          # the same episodes, connectivity), then the closest misses, then the margin, then the
                          # return; 'return' ranks by the return alone, which favoured crowded policies
  figure_every: 3000
  progress: true
