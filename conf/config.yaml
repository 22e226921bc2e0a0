# flock_torchrl: the composed config of flock-train and flock-eval.
# Groups mirror the package: env/ -> flock_torchrl.envs, algorithm/ + model/ -> modules & objectives,
# replay/ -> flock_torchrl.replay, logger/ -> trainers.run_logger. `base_config` is the typed schema
# (flock_torchrl/config/schema.py, derived from the dataclasses that hold the env and algorithm defaults):
# an unknown key or a wrong type fails at compose time.
defaults:
  - base_config
  - replay: rank            # must precede algorithm: algorithm/* picks its replay default
  - algorithm: per_maddpg
  - env: static
  - model: mlp
  - logger: tensorboard
  - eval: default
  - experiment: paper
  - _self_

seed: 0
device: cpu
resume: null          # flock-train resume=RUN_DIR continues RUN_DIR from checkpoints/last.pt
checkpoint: null      # flock-eval checkpoint=PATH | pretrained:<scenario>_<algorithm>
num_threads: 1        # torch intra-op threads; small MLPs at batch 1024 run best on one (benchmarks/train_throughput.py)
policy: maddpg        # flock-eval: maddpg (needs checkpoint) | olfati_saber | random
experiment_name: ${algorithm.name}_${env.scenario}

hydra:
  run:
    dir: ${run_dir:${resume},outputs/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${algorithm.name}_${env.scenario}_seed${seed}
  output_subdir: ${hydra_subdir:${resume}}
  job:
    chdir: false
