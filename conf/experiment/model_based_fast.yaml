# @package _global_
# model_based_paper (the paper's DDPG learner) at about a quarter of the CPU time: one gradient update per 4 transitions at batch
# 128 (400 updates per iteration of 8 envs x 200 steps, against 1600 at batch 64) and the
# closed-form float64 2-link step (env.dynamics_algorithm=closed_form, equal to the default step to
# 1e-11). Everything else is model_based_paper's. Measured against it, three seeds, 1800 episodes:
# docs/results.md, "Model-based results" (it learns more slowly per episode).
# Run: python -m snake_rl.train +experiment=model_based_fast
defaults:
  - model_based_paper
  - _self_

run_name: model_based_fast
env:
  dynamics_algorithm: closed_form
agent:
  batch_size: 128
train:
  updates_per_batch: 400
