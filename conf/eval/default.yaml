# flock-eval and the in-training evaluation.
episodes: 200         # fresh episodes per evaluation
seed: 123             # eval env seed, distinct from training seeds
num_envs: 200         # (ours) episodes run side by side
gif: true
output_dir: null      # null -> next to the checkpoint (or the Hydra run dir)
