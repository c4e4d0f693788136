# Replay buffer (TensorDictReplayBuffer over a LazyTensorStorage in RAM).
defaults:
  - buffer_schema
  - _self_

capacity: 1000000
storage: lazy_tensor
sample_chunk: 256  # minibatches per buffer sample call (uniform sampling: same distribution as one per update)
# reflection: mirror each sampled transition with probability 1/2 by the task's symmetry (the snake
# arm: every yaw angle, rate and torque changes sign; docs/training.md, "Symmetry augmentation")
augment: none
