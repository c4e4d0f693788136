# @package _global_
# The residual corrector learned OFFLINE from a residual log (docs/data_driven.md, "Offline residual
# from logs"): the same MDP as +experiment=closed_loop_online (the desired tip now and 1 / 5 / 10
# samples ahead, the measured error, the previous offset; the offset within 3 cm), but the learner
# reads only a log recorded under an excitation policy on top of the database's PID (the cache's log
# of this env: built when missing, python -m snake_rl.data.build_residual; env.log=DIR: your own).
# The default log: 85 min of robot time (the online corrector's budget) under the task-space
# integrator plus AR(1) noise of 1 cm std (conf: env.log_build, snake_rl/data/residual_config.py).
# The learner: the best offline method measured (docs/data_driven.md, "Offline residual from logs"),
# the model-based peer agent=mpc (an ARX model of the error response by least squares, and an MPC
# on it); its fit is the first update. The RL learners on the same log:
#   agent=td3bc agent.policy_noise=0.1 agent.noise_clip=0.3 train.episodes=20 train.updates_per_episode=1000 train.eval_at=[20]   (TD3+BC)
#   agent=iql   train.episodes=10 train.updates_per_episode=1000 train.eval_at=[10]   (IQL, TorchRL IQLLoss)
# The greedy episodes after each iteration (train.num_envs rows) and the final evaluation only
# monitor; nothing learns from them.
# Run: python -m snake_rl.train +experiment=offline_residual ; then python -m snake_rl.evaluation RUN_DIR
# A robot with no model (docs/data.md, "Training on it"): env.database=IMPORTED_DB env.log=IMPORTED_LOG
# trains with no simulator (no greedy episodes, no evaluation); then python -m snake_rl.evaluation.offline RUN_DIR
defaults:
  - override /preset: none
  - override /env: closed_loop_tracking
  - override /agent: mpc
  - override /network: paper

run_name: offline_residual
env:
  samples_per_episode: 100
  offset_bound: 0.03
  action: offset
  eval_envs: 16
  log_build: {budget_minutes: 85.0}
agent:
  # td3bc / iql (agent=...): the online corrector's discount and reward scale (the fields every
  # agent's schema has; TD3+BC's target smoothing of the online corrector is set on its command line)
  gamma: 0.95
  reward_scale: 100.0
  batch_size: 256
network:
  actor_out_init: 3.0e-3
train:
  offline: true
  # mpc: one iteration, whose first update fits the model
  episodes: 1
  updates_per_episode: 1
  num_envs: 4
  eval_at: [1]
  keep_best: false
  checkpoint_every: 0
