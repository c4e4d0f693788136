# @package _global_
# Residual RL in closed loop (issue 9, env.corrector.mode=online; the paper's "continuous learning"):
# TD3 learns a bounded set-point offset while the database's controller (the joint-space PID of the
# default realistic database) drives the database's robot (conf/plant/realistic.yaml, plant_seed 0),
# one batch row per trajectory (snake_rl.envs.ClosedLoopTrackingEnv). Observation: the desired tip
# now and 1 / 5 / 10 samples (0.1 / 0.5 / 1 s) ahead, the measured tracking error, the previous
# offset; action: the offset (|.| <= 3 cm per axis); reward: -|x_meas - x_des| at the next 0.1 s
# sample. Online collection (not train.offline); no warm start from an offline corrector (its
# input and output differ: snake_rl/tasks/closed_loop_online.py).
# Run: python -m snake_rl.train +experiment=closed_loop_online ; evaluate on the held-out paths:
# python -m snake_rl.evaluation RUN_DIR [--plant SEED]
defaults:
  - override /preset: none
  - override /env: dataset_tracking
  - override /agent: td3
  - override /network: paper

run_name: closed_loop_online
env:
  # one episode = 100 env steps of 0.1 s (10 s of a 100 s training trajectory, random start)
  samples_per_episode: 100
  corrector:
    mode: online
    offset_bound: 0.03
agent:
  # an offset acts on the error over the next samples (the PID's lag), not only the next one
  gamma: 0.9
  # rewards are tip errors in metres (about -0.015 per step): x100 for the critic
  reward_scale: 100.0
  batch_size: 128
  # exploration and target smoothing in metres of offset (the defaults are in units of 1)
  gauss_sigma_init: 0.006
  gauss_sigma_end: 0.002
  gauss_annealing_steps: 20000
  policy_noise: 0.003
  noise_clip: 0.009
train:
  episodes: 240
  num_envs: 16
  # one iteration = 16 episodes = 1600 transitions; one update per transition
  updates_per_batch: 1600
  warmup_frames: 1600
  eval_at: [0, 240]
  eval_envs: 8
  checkpoint_every: 80
