# @package _global_
# The paper's Section 3: DDPG on the 2-link model-based snake arm, torque actions bounded by
# 5 N m, 1800 episodes of 200 steps of 0.05 s. Run: python -m snake_rl.train +experiment=model_based
defaults:
  - override /env: snake_arm
  - override /agent: ddpg
  - override /network: paper

run_name: model_based
env:
  disturbance: none
train:
  episodes: 1800
  num_envs: 8
  # MATLAB's ratio: one gradient update per collected transition (8 envs x 200 steps)
  updates_per_batch: 1600
  warmup_frames: 1600
  eval_at: [0, 12, 1000, 1800]
  eval_envs: 32
  checkpoint_every: 200
