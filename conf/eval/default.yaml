# flock-eval: its episodes and outputs. The in-training evaluation reads train.eval_every / eval_episodes / eval_seed.
episodes: 200         # fresh episodes per evaluation
seed: 123             # eval env seed, distinct from training seeds
num_envs: 200         # (ours) episodes run side by side
gif: true
output_dir: null      # null -> next to the checkpoint (or the Hydra run dir)
