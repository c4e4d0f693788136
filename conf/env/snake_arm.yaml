# The model-based snake arm (snake_rl.envs.SnakeEnv): the paper's Section 3 2-link arm,
# torque actions bounded by tau_max, 200 steps of 0.05 s per episode, reward weights 7 / 1.
# Schema: snake_rl.config.SnakeArmEnvConfig (every SnakeEnv option, with the env's defaults;
# more options, e.g. per-coordinate vectors, through env.extra).
# Learnable settings (docs/training.md, "Model-based: what makes it learnable"): angles wrapped
# to (-pi, pi] (the pose is 2 pi periodic) and geared joints: reflected rotor inertia
# 0.1 kg m^2 and gear friction 0.5 N m s/rad (terminal speed 5 N m / 0.5 = 10 rad/s). The
# SnakeEnv defaults (armature 1e-3, damping 0, no wrapping) spin up to 100 rad/s within a few
# steps: env.armature=1e-3 env.damping=0 env.wrap_angles=false restores them.
defaults:
  - snake_arm_schema
  - _self_

kind: snake_arm
n_links: 2
dt: 0.05
max_steps: 200
tau_max: 5.0
w_q: 7.0
w_qd: 1.0
disturbance: none
wrap_angles: true
armature: 0.1
damping: 0.5
# RK4 substeps per 0.05 s control step. The geared joints (armature 0.1, damping 0.5) are slow
# enough that 4 substeps reach float32 accuracy: one step from random states (|q| < pi,
# |qd| < 10, |tau| < 5) against a 200-substep float64 reference, p99 error 1.1e-6 rad and
# 1.2e-5 rad/s (2 substeps: 1.7e-5, 2.0e-4; 10: 5.6e-7, 1.8e-6), measured with the snippet in
# docs/environment.md ("Substeps with the geared-joint physics").
substeps: 4

