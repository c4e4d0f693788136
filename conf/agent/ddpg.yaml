# DDPG (torchrl.objectives.DDPGLoss with target actor and critic), the paper's settings:
# Adam, critic lr 5e-4, actor lr 1e-3, soft target updates with tau 0.01, OU exploration
# with MATLAB's defaults (theta 0.15, sigma 0.3, dt = env sample time, no annealing).
defaults:
  - agent_schema
  - _self_

name: ddpg
actor_lr: 1.0e-3
critic_lr: 5.0e-4
gamma: 0.99
tau: 0.01
batch_size: 64
loss_function: l2
policy_delay: 1
exploration: ou
ou_theta: 0.15
ou_sigma: 0.3
