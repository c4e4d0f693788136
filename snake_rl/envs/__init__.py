"""Environments: the TorchRL :class:`SnakeEnv` (batched torque control of the snake arm) and
the shared task pieces; the Gymnasium env ``snake_rl/SnakeArm-v0`` is in :mod:`snake_rl.gym_env`."""

from snake_rl.envs.config import DISTURBANCES, EXTRA_OBS, SnakeArmConfig, gravity_torque_bound
from snake_rl.envs.core import SnakeArmCore, snake_reward
from snake_rl.envs.snake_env import SnakeEnv

__all__ = [
    "SnakeEnv",
    "SnakeArmConfig",
    "SnakeArmCore",
    "snake_reward",
    "gravity_torque_bound",
    "DISTURBANCES",
    "EXTRA_OBS",
]
# other envs: add "from snake_rl.envs.<module> import <Env>" below and extend __all__
from snake_rl.envs.dataset_tracking import DatasetTrackingEnv  # noqa: E402  (the data-driven env)

__all__ += ["DatasetTrackingEnv"]
