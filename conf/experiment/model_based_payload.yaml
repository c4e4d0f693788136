# @package _global_
# A variant of the model-based task that leaves a learner room (docs/evaluation.md, "a payload
# unknown to the controllers"): the arm carries a 0.3 kg payload at the second link's mass point
# (the model's point-mass convention; 60 % of the link's 0.5 kg), which no controller's model
# knows: the second link's mass is 1.6 times the nominal one in the simulated arm only. Holding the
# stretched arm then needs 4.27 N m at the first pitch joint, 85 % of the 5 N m bound (nominal:
# 2.94 N m). The learner trains on the loaded arm and does not observe the payload.
# Run: python -m snake_rl.train +experiment=model_based_payload
defaults:
  - model_based
  - _self_

run_name: model_based_payload
env:
  mass_scale_range: [[1.0, 1.6], [1.0, 1.6]]
