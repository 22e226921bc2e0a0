# @package _global_
# The main job (the default experiment): the paper's run (experiment=paper: 60,000 episodes, the same cadence of
# evaluations and checkpoints) with learning rates of ours. experiment=paper keeps the paper's exact algorithm;
# experiment=quick / smoke are budgets over the paper's algorithm settings.
defaults:
  - paper
  - _self_
algorithm:
  # the paper's 0.01, (ours) decaying linearly to 10% of it by the last episode. Chosen on 1,000 validation
  # episodes of static with the firm reward (env/reward=firm), seeds 0 and 1 (docs/results.md, "The main job's
  # recipe"): each best.pt met the whole quality bar (CCBRO 0.94x the controller's), each last.pt 3 and 4 of the 4
  # criteria; starting at 0.003 instead, the last checkpoints met 2 and 3, and decaying to 2% stalled a seed
  actor_lr: 0.01
  critic_lr: 0.01
  lr_final_fraction: 0.1
