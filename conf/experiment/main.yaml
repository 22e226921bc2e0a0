# @package _global_
# The main job (the default experiment): the paper's run (experiment=paper: 60,000 episodes, the same cadence of
# evaluations and checkpoints) with learning rates of ours. experiment=paper keeps the paper's exact algorithm;
# experiment=quick / smoke are budgets over the paper's algorithm settings.
defaults:
  - paper
  - _self_
algorithm:
  # (ours) 0.3x the paper's 0.01, decaying linearly to 10% of it by the last episode. On static, with the firm
  # reward (env/reward=firm), seeds 0 and 1 each had a best.pt meeting the whole quality bar on 1,000 validation
  # episodes, CCBRO 0.91-0.93x the controller's; to 2% instead of 10%, seed 1 stalled (success 0.71); with the
  # paper's constant 0.01, best and last checkpoints differed by 1-2 criteria (docs/results.md, "The main job's
  # recipe")
  actor_lr: 0.003
  critic_lr: 0.003
  lr_final_fraction: 0.1
