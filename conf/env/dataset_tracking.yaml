# The data-driven env (snake_rl.envs.DatasetTrackingEnv): replays the PID trajectory database.
# Observation: measured tip (3); action: corrected position (3) in the workspace box; reward:
# -|action - x_des|; an episode: samples_per_episode consecutive samples of one trajectory.
# Schema: DatasetTrackingEnvConfig (snake_rl/envs/dataset_kind.py), every field documented there.
defaults:
  - dataset_tracking_schema
  - _self_

kind: dataset_tracking
# null: the cache $SNAKE_RL_CACHE (default ~/.cache/snake_rl)/pid_db_n<build_n_trajectories>,
# built automatically (python -m snake_rl.data.build) when missing; or a database directory.
database: null
build_n_trajectories: 8
build_overrides: {}
samples_per_episode: 100
start: random
# rows of the database: 0 is the paper's circle, then the varied trajectories.
# null = every row not in the other list.
train_trajectories: null
heldout_trajectories: [-2, -1]
workspace: data
workspace_margin: 0.05
eval_rows_plot: 1
dtype: float32
