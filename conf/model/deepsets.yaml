# @package _global_
# One permutation-invariant actor and one pooled centralized critic for every robot (docs/set_policy.md): their
# size does not depend on the number of robots, so a policy trained with one flock size flies another.
model:
  name: deepsets
  actor:            # the head on [own features, pooled neighbours, pooled obstacles]
    depth: 2        # as the paper's MLPs: two hidden layers of 64
    num_cells: 64
    activation: relu
  critic:           # the head on [own features, own action, pooled other robots, pooled obstacles]
    depth: 2
    num_cells: 64
    activation: relu
  set_encoder:      # one MLP per element (other robot, obstacle), then a masked pool over the set
    depth: 1        # one hidden layer: how near a neighbour is, a radial function of its offset, takes one; a
                    # single linear layer + ReLU per element (depth 0, 1.3x faster rounds) sees only half-planes
    num_cells: 64   # the encoding size of one element, as wide as the heads
    pooling: mean_max  # the mean keeps the flock's average, the max the nearest threat; both cost little
algorithm:
  parameter_sharing: true  # one set of weights for all robots is what makes the networks N-agnostic
