# The model-based snake arm (snake_rl.envs.SnakeEnv): the paper's Section 3 2-link arm,
# torque actions bounded by tau_max, 200 steps of 0.05 s per episode, reward weights 7 / 1.
# Schema: snake_rl.config.SnakeArmEnvConfig (every SnakeEnv option, with the env's defaults;
# more options, e.g. per-coordinate vectors, through env.extra).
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
