# @package _global_
# The paper's Table 3, original: samples per episode and actor extra hidden layers (Section 4.3).
env:
  samples_per_episode: 100
network:
  actor_extra_hidden: []
train:
  updates_per_batch: 250   # one update per 4 transitions at train.num_envs=10
