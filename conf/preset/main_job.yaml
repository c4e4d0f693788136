# @package _global_
# The README's main job (`make train` = `python -m snake_rl.train preset=main_job`): the paper's
# model-based task with the settings of +experiment=model_based, shortened to 192 episodes so
# that it learns within a few minutes on 2 cores (measured: docs/training.md, "The main job").
defaults:
  - /experiment/model_based
  - _self_

run_name: main_job
train:
  episodes: 192
  eval_at: [0, 192]
  eval_envs: 16
  checkpoint_every: 100
