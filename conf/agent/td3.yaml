# TD3 (torchrl.objectives.TD3Loss): twin critics, target policy smoothing, delayed actor.
defaults:
  - agent_schema
  - _self_

name: td3
actor_lr: 1.0e-3
critic_lr: 5.0e-4
gamma: 0.99
tau: 0.01
batch_size: 64
loss_function: l2
policy_delay: 2
exploration: gaussian
gauss_sigma_init: 0.5
gauss_sigma_end: 0.5
policy_noise: 0.2
noise_clip: 0.5
# first: the actor maximises critic 0 (TD3Loss); mean: the mean of the num_qvalue_nets critics (fast update only)
actor_q: first
