# @package _global_
# One permutation-invariant actor and one pooled centralized critic for every robot (docs/set_policy.md): their
# size does not depend on the number of robots, so a policy trained with one flock size flies another. The heads
# (model.actor / model.critic: on [own features, pooled neighbours, pooled obstacles] and [own features, own action,
# pooled other robots, pooled obstacles]) and the per-element encoders (model.set_encoder: one MLP per other robot
# or obstacle, then a masked pool) take their sizes from flock_torchrl/modules/sizes.py, where each is explained.
model:
  name: deepsets
  set_encoder: {}
algorithm:
  parameter_sharing: true  # one set of weights for all robots is what makes the networks N-agnostic
  update_mode: sequential  # the batched update stacks separate per-robot networks; a shared one steps N times a round
