# @package _global_
# The paper's Table 3 as ONE sweep of four runs (Section 4.3): original (100 samples per
# episode), group 1 (10 samples), group 2 (10 samples + an actor hidden layer of 150 units),
# group 3 (100 samples + the layer); each group is a file of conf/ablation/.
# Run: python -m snake_rl.train +experiment=ablation_layers        (no -m needed)
#      python -m snake_rl.train +experiment=ablation_layers seed=0,1,2   (x 3 seeds)
# Report: python -m snake_rl.report multirun/ablation_layers/DATE/TIME
defaults:
  - data_driven
  - /ablation: original
  - _self_

run_name: ablation_layers
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      ablation: original,group1,group2,group3
