# TorchRL WandbLogger, offline by default: runs land in <run dir>/wandb/offline-run-*,
# upload later with `wandb sync <run dir>/wandb/offline-run-*`. offline=false logs online.
defaults:
  - logger_schema
  - _self_

backend: wandb
project: snake_rl
offline: true
