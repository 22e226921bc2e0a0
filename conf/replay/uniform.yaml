# Uniform replay (plain MADDPG).
name: uniform
capacity: 1000000
prioritized: false
beta_final: null
sampler:
  _target_: torchrl.data.replay_buffers.samplers.RandomSampler
