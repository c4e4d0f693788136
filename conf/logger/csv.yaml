# TorchRL CSVLogger under <run dir>/logs (metrics.csv and eval.csv are always written too).
defaults:
  - logger_schema
  - _self_

backend: csv
