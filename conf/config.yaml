# The main config of `python -m snake_rl.train`. Its schema is `base_config`
# (snake_rl.config.Config): unknown keys and wrong types are rejected at composition.
# Without overrides: a short model-based DDPG run of the 2-link arm (200 episodes on 16 envs).
# The README's main job (`make train`) is `python -m snake_rl.train preset=main_job`: a short
# model-based DDPG run that learns (conf/preset/main_job.yaml).
defaults:
  - base_config
  - _self_
  - env: snake_arm
  - agent: ddpg
  - network: paper
  - buffer: default
  - logger: csv
  # preset=main_job: the README's main job (`make train`, conf/preset/main_job.yaml)
  - preset: none
  # sweeps (-m, or an experiment with hydra.mode: MULTIRUN) run as local processes by default
  # (joblib, one job per core: hydra.launcher.n_jobs=N to change); hydra/launcher=basic runs
  # them one after the other in this process, submitit_local / submitit_slurm on clusters
  - override hydra/launcher: joblib

hydra:
  run:
    dir: outputs/${run_name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${run_name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
