# @package _global_
# The README's main job (`make train` = `python -m snake_rl.train preset=main_job`): a short run
# of the paper's model-based task (2-link arm, torques, DDPG with the paper's networks and
# learning rates) that learns within a few minutes on 2 cores: the agent settings of
# conf/experiment/model_based.yaml (why: docs/training.md, "Model-based: what makes it
# learnable"; Gaussian exploration 1.5 -> 0.3 N m, reward_scale 0.1, gamma 0.95, near-zero
# initial actor output), 192 episodes on 8 envs instead of the paper's 1800, one update per
# transition. Measured: docs/training.md, "The main job". Experiments (+experiment=NAME) set preset=none.
defaults:
  - override /agent: ddpg

run_name: main_job
agent:
  gamma: 0.95
  reward_scale: 0.1
  exploration: gaussian
  gauss_sigma_init: 1.5
  gauss_sigma_end: 0.3
  gauss_annealing_steps: 300000
network:
  actor_out_init: 3.0e-3
train:
  episodes: 192
  num_envs: 8
  updates_per_batch: 1600
  warmup_frames: 1600
  eval_at: [0, 192]
