# The paper's networks (Figures 5 and 6). Critic: observation FC128-ReLU-FC200, action FC200,
# added, ReLU, FC1. Actor: FC128-ReLU-FC200-ReLU-FC(action)-tanh-scale.
# The paper's ablation adds one actor hidden layer of 150 units: network.actor_extra_hidden=[150].
defaults:
  - network_schema
  - _self_

critic_obs_layers: [128, 200]
critic_action_layer: 200
actor_layers: [128, 200]
actor_extra_hidden: []
