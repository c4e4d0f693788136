# @package _global_
# The model-based task's learner trained with domain randomisation over the robustness table's
# ranges (docs/evaluation.md, "robustness"): every episode draws each link's mass from x[0.8, 1.2]
# and its length from x[0.9, 1.1] of the nominal arm, and an additive joint torque uniform in
# [-1, 1] N m per coordinate, held for the whole episode (disturbance "steps" with a hold of one
# episode). The learner does not observe the draw. Encoder noise is left out: 1e-3 rad changes no
# controller's reward by more than 0.1 (the same table).
# Run: python -m snake_rl.train +experiment=model_based_robust
defaults:
  - model_based
  - _self_

run_name: model_based_robust
env:
  mass_scale_range: [0.8, 1.2]
  length_scale_range: [0.9, 1.1]
  disturbance: steps
  disturbance_scale: 1.0
  disturbance_hold: ${env.max_steps}
