# @package _global_
# The paper's Section 3: DDPG on the 2-link model-based snake arm, torque actions tanh x 5 N m,
# 200 steps of 0.05 s per episode, reward -(7 |q|^2 + |qd|^2), target q = 0, 1800 episodes.
# Run: python -m snake_rl.train +experiment=model_based
# The learnable settings (why and what was measured: docs/training.md, "Model-based: what
# makes it learnable", and docs/results.md, "Model-based results"):
# - env.wrap_angles: the pose is 2 pi periodic, so reward and observation use q in (-pi, pi];
# - geared joints: reflected rotor inertia armature 0.1 kg m^2 and gear friction damping
#   0.5 N m s/rad (with armature 1e-3 the distal yaw inertia is ~0.01 kg m^2 and one 0.05 s step
#   of 5 N m adds ~20 rad/s; with damping 0.1 the arm still spun at 50 rad/s and DDPG failed);
# - network.actor_out_init 3e-3 (DDPG's output-layer init: the untrained actor outputs ~0);
# - exploration: additive Gaussian noise of 1.5 N m annealed to 0.3 N m over 300k frames
#   (MATLAB's OU noise, stationary std 0.55 N m with a 6.7 s correlation time, covers ~10 % of
#   the +-5 N m box: the critic extrapolated to the unseen torques, the actor saturated within
#   two iterations and stayed in tanh's flat region);
# - agent.reward_scale 0.1 and agent.gamma 0.95 (the paper gives no discount): DDPG's
#   maximisation bias, amplified by 1 / (1 - gamma), made Q(s0, a0) positive (+300 reward
#   units against a Monte-Carlo return of -300) with reward_scale 1e-2 and gamma 0.99.
# The paper's learning rates (actor 1e-3, critic 5e-4), tau 0.01 and batch 64 are kept.
defaults:
  - override /preset: none
  - override /env: snake_arm
  - override /agent: ddpg
  - override /network: paper

run_name: model_based
env:
  disturbance: none
  wrap_angles: true
  armature: 0.1
  damping: 0.5
  init_q_range: [-1.0, 1.0]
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
  episodes: 1800
  num_envs: 8
  # MATLAB's ratio: one gradient update per collected transition (8 envs x 200 steps)
  updates_per_batch: 1600
  warmup_frames: 1600
  eval_at: [0, 12, 100, 200, 400, 600, 800, 1000, 1200, 1400, 1600, 1800]
  eval_envs: 32
  checkpoint_every: 200
