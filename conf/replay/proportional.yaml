# TorchRL's own proportional PrioritizedSampler (C++ segment trees), for comparison.
name: proportional
capacity: 1000000
prioritized: true
beta_final: 1.0
sampler:
  _target_: torchrl.data.replay_buffers.samplers.PrioritizedSampler
  max_capacity: ${..capacity}
  alpha: 0.6               # Schaul et al. 2016, proportional
  beta: 0.4
  eps: 1.0e-6
  reduction: max
