# @package _global_
# Minutes: enough to see learning start on the free scenario.
train:
  episodes: 6000
  eval_every: 1000
  eval_episodes: 50
  checkpoint_every: 1000
  keep_checkpoints: 2
  figure_every: 3000
