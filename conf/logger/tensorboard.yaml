# TorchRL TensorboardLogger under <run dir>/tensorboard (metrics.csv and eval.csv are always
# written too); needs the `dashboards` extra (pip install -e ".[dashboards]"). View with
# `tensorboard --logdir <run or sweep dir>`.
defaults:
  - logger_schema
  - _self_

backend: tensorboard
