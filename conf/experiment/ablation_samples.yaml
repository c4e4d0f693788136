# @package _global_
# Samples per episode: the paper's 100 against its ablation's 10 (Section 4.3, groups
# "original" and 1), as one sweep. Updates per iteration scale with the transitions
# (ablation groups set both). Run: python -m snake_rl.train +experiment=ablation_samples
defaults:
  - data_driven
  - /ablation: original
  - _self_

run_name: ablation_samples
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      ablation: original,group1
