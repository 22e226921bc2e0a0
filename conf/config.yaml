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
  - experiment: main       # experiment=paper: the paper's exact algorithm settings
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
    # a function of the job's overrides, so that the same sweep launched again finds (and continues) its runs
    subdir: ${sweep_subdir:${algorithm.name},${env.scenario},${seed},${hydra.job.override_dirname}}
  output_subdir: ${hydra_subdir:${resume},${hydra.runtime.output_dir}}
  job:
    chdir: false
    config:
      override_dirname:
        # algorithm, env, seed: already in the directory's name; the rest: logistics that a resume may change,
        # so that a sweep launched again with other logging or cadence continues the same runs
        exclude_keys: [algorithm, env, seed, logger, train.progress, train.eval_every, train.figure_every,
                       train.checkpoint_every, train.keep_checkpoints, train.save_buffer, train.resume_without_buffer,
                       train.final_buffer]
