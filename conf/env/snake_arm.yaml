# The model-based snake arm (snake_rl.envs.SnakeEnv): the paper's Section 3 2-link arm with
# geared joints. Schema: snake_arm_schema, derived from snake_rl.envs.SnakeArmConfig: every
# SnakeEnv option is a field here, with SnakeArmConfig's default (documented there and in
# docs/environment.md), e.g. env.n_links=3, env.tau_max=[5,5,2,2], env.disturbance=constant.
# The paper's bare point-mass joints: env=snake_arm_light.
defaults:
  - snake_arm_schema
  - _self_

kind: snake_arm
