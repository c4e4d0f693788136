# @package _global_
# The paper's Section 3 disturbed run: model_based with an additive constant torque
# disturbance of 1 N m on every coordinate.
# Run: python -m snake_rl.train +experiment=model_based_disturbed
defaults:
  - model_based
  - _self_

run_name: model_based_disturbed
env:
  disturbance: constant
  disturbance_scale: 1.0
