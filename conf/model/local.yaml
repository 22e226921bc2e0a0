# @package _global_
# A swarm model whose cost per robot does not grow with N (docs/scaling.md): each robot observes only its
# env.observed_neighbours nearest robots (the local observation: 6 + 5 K + 5 M features whatever N is), the shared
# set actor of model=deepsets reads that neighbourhood, and the critic reads robot i's model.critic_neighbours nearest
# robots (their features and actions), the obstacles it perceives and the flock's mean own features. A TD target then
# needs the target actions of K + 1 robots, not N.
model:
  name: local
  # (ours) one linear layer + ReLU of 32 per element, pooled by mean and max: the element encoders are most of the
  # round's cost, and these are what keeps a round at N = 6 within 1.5x the per-robot MLPs' (benchmarks/bench_scaling.py;
  # 64 units with a hidden layer cost 3.4x as much)
  set_encoder:
    depth: 0
    num_cells: 32
  # (ours) six: the nearest neighbours of a robot in a hexagonal flock, all the robots within contact range of it
  critic_neighbours: 6
env:
  observed_neighbours: 6  # (ours) as many as the critic reads: every robot the policy must keep apart from
algorithm:
  parameter_sharing: true  # one set of weights for all robots is what makes the networks N-agnostic
  # one step of the shared critic and actor per round on every robot's rows of one batch: the networks run on
  # [batch, N] rows once, so a round costs O(N), where stepping the shared networks once per robot costs N times more
  update_mode: joint
  sample_per_agent: false  # the joint step reads one batch for all robots
  batch_size: 512  # (ours) 512 samples x N robots' rows per step, as model=deepsets's recipe
