# SLURM preset for sweeps: flock-train -m hydra/launcher=slurm hydra.launcher.partition=<yours> ...
# One run per job; a paper run needs ~15-25 min of 2 cores (benchmarks/train_throughput.py).
defaults:
  - submitit_slurm
timeout_min: 120
cpus_per_task: 2
tasks_per_node: 1
mem_gb: 8
nodes: 1
array_parallelism: 18      # the 3 scenarios x 2 algorithms x 3 seeds sweep at once
