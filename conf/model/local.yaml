# @package _global_
# A swarm model whose cost per robot does not grow with N (docs/scaling.md): each robot observes only its
# env.observed_neighbours nearest robots (the local observation: 6 + 5 K + 5 M features whatever N is), the shared
# set actor of model=deepsets reads that neighbourhood, and the critic reads robot i's model.critic_neighbours nearest
# robots (their features and actions), the obstacles it perceives and the flock's mean own features. A TD target then
# needs the target actions of K + 1 robots, not N.
model:
  name: local
  set_encoder: {}
  # (ours) six: the nearest neighbours of a robot in a hexagonal flock, all the robots within contact range of it
  critic_neighbours: 6
env:
  observed_neighbours: 6  # (ours) as many as the critic reads: every robot the policy must keep apart from
algorithm:
  parameter_sharing: true  # one set of weights for all robots is what makes the networks N-agnostic
  update_mode: sequential  # the batched update stacks separate per-robot networks; a shared one steps N times a round
