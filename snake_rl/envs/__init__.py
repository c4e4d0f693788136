"""Environments: the TorchRL :class:`SnakeEnv` (batched torque control of the snake arm),
:class:`DatasetTrackingEnv` (database replay), :class:`ClosedLoopTrackingEnv` (residual set-point
offsets in the closed loop) and the shared task pieces; the Gymnasium env ``snake_rl/SnakeArm-v0`` is in :mod:`snake_rl.gym_env`."""

from snake_rl.envs.closed_loop_tracking import ClosedLoopTrackingEnv
from snake_rl.envs.config import (
    DISTURBANCES,
    EXTRA_OBS,
    GEARED_JOINTS,
    JOINT_PRESETS,
    LIGHT_JOINTS,
    SnakeArmConfig,
    gravity_torque_bound,
)
from snake_rl.envs.core import SnakeArmCore, snake_reward
from snake_rl.envs.dataset_tracking import DatasetTrackingEnv
from snake_rl.envs.snake_env import SnakeEnv

__all__ = [
    "SnakeEnv",
    "DatasetTrackingEnv",
    "ClosedLoopTrackingEnv",
    "JOINT_PRESETS",
    "GEARED_JOINTS",
    "LIGHT_JOINTS",
    "SnakeArmConfig",
    "SnakeArmCore",
    "snake_reward",
    "gravity_torque_bound",
    "DISTURBANCES",
    "EXTRA_OBS",
]
