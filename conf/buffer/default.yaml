# Replay buffer (TensorDictReplayBuffer over a LazyTensorStorage in RAM).
defaults:
  - buffer_schema
  - _self_

capacity: 1000000
storage: lazy_tensor
sample_chunk: 256  # minibatches per buffer sample call (uniform sampling: same distribution as one per update)
