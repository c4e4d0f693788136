# @package _global_
# The paper's Table 3, group2: samples per episode and actor extra hidden layers (Section 4.3).
env:
  samples_per_episode: 10
network:
  actor_extra_hidden: [150]
train:
  updates_per_batch: 25    # one update per 4 transitions at train.num_envs=10
