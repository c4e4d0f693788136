# @package _global_
# The README's main job (`make train` = `python -m snake_rl.train preset=main_job`): the paper's
# model-based task with the learner of +experiment=model_based, shortened to 192 episodes, with
# 600 gradient updates per iteration of 8 envs x 200 steps (one per 2.7 transitions, against the
# experiment's 400) so that it learns within two minutes on 2 cores (measured on three seeds:
# docs/training.md, "The main job").
defaults:
  - /experiment/model_based
  - _self_

run_name: main_job
train:
  episodes: 192
  updates_per_batch: 600
  eval_at: [0, 192]
  eval_envs: 16
  checkpoint_every: 100
