# TorchRL WandbLogger, offline by default (WANDB_MODE=offline for the run, no login, no network,
# an API key in the environment is not used): runs land in <run dir>/wandb/offline-run-*.
# Upload later: `wandb sync <run dir>/wandb/offline-run-*` (docs/dashboards.md, sweeps too).
# offline=false logs online. group: null = <run_name>-<date>_<time> of the sweep (or run) dir.
defaults:
  - logger_schema
  - _self_

backend: wandb
project: snake_rl
offline: true
