# Paper §V.A and openai/maddpg defaults (SPEC §4).
gamma: 0.95
tau: 0.01                # SoftUpdate: theta' <- tau theta + (1 - tau) theta'
actor_lr: 0.01
critic_lr: 0.01
lr_final_fraction: 1.0   # (ours) both rates decay linearly to this fraction over the update rounds; 1.0 = constant
batch_size: 1024
update_every: 100        # one update round per 100 environment transitions, whatever env.num_envs is
learning_starts: 61440   # 1024 * 60 transitions, as in openai/maddpg
max_grad_norm: 0.5
fused_adam: true         # (ours) Adam's fused kernel: the same update up to rounding, ~1 ms less per round on CPU
actor_regularization: 0.01    # (ours) x10 openai/maddpg's 1e-3 * mean(pre-tanh^2): keeps tanh out of saturation,
                              # where the bang-bang start broke the chain (docs/reward_design.md)
sample_per_agent: true
parameter_sharing: false      # the paper's future work; off by default
update_mode: batched     # (ours) batched = the N agents' critic and actor steps of a round in one stacked pass (same
                         # math; all N batches are sampled before the N priority updates); sequential = agent by
                         # agent, Algorithm 1 as written (needed for parameter_sharing=true)
noise:
  # (ours) additive Gaussian exploration in force units (|F| <= 2), annealed linearly
  sigma_init: 1.0
  sigma_end: 0.05
  anneal_fraction: 0.8     # of train.episodes
