# @package _global_
# The README's main job (`make train` = `python -m snake_rl.train preset=main_job`): a short model-based run of
# the 2-link arm that learns within a few minutes on 2 cores. TD3 (its twin critics keep Q from
# over-estimating where DDPG's single critic diverged on this task, docs/results.md) with the
# settings measured to learn there: actor lr 1e-4, critic lr 1e-3, rewards scaled by 1e-2, a
# near-zero initial actor output; 96 episodes on 8 envs, 1600 updates per 8 episodes (MATLAB's one
# update per transition). Measured: greedy eval reward -4065 before, -515 after (PD baseline -83),
# 2 min 35 s wall (docs/training.md). Experiments (+experiment=NAME) set preset=none.
defaults:
  - override /agent: td3

run_name: main_job
agent:
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  reward_scale: 1.0e-2
network:
  actor_out_init: 3.0e-3
train:
  episodes: 96
  num_envs: 8
  updates_per_batch: 1600
  warmup_frames: 1600
  eval_at: [0, 96]
