# TD3+BC (torchrl.objectives.TD3BCLoss), for offline learning from a replay buffer the env
# kind provides (train.offline=true); online it behaves like TD3 with a behaviour-cloning term.
defaults:
  - agent_schema
  - _self_

name: td3bc
actor_lr: 1.0e-3
critic_lr: 5.0e-4
gamma: 0.99
tau: 0.01
batch_size: 256
loss_function: l2
policy_delay: 2
exploration: gaussian
gauss_sigma_init: 0.5
gauss_sigma_end: 0.5
policy_noise: 0.2
noise_clip: 0.5
bc_alpha: 2.5
