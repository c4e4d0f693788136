"""Environments: the TorchRL :class:`SnakeEnv` (batched torque control of the snake arm),
:class:`DatasetTrackingEnv` (database replay), :class:`ClosedLoopTrackingEnv` (residual set-point
offsets in the closed loop) and the shared task pieces; the Gymnasium env ``snake_rl/SnakeArm-v0`` is in :mod:`snake_rl.gym_env`.

The names are imported from their modules at first use (:mod:`snake_rl.lazy`)."""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.envs.closed_loop_tracking": ["ClosedLoopTrackingEnv"],
        "snake_rl.envs.config": [
            "DISTURBANCES",
            "EXTRA_OBS",
            "GEARED_JOINTS",
            "JOINT_PRESETS",
            "LIGHT_JOINTS",
            "SnakeArmConfig",
            "gravity_torque_bound",
        ],
        "snake_rl.envs.core": ["SnakeArmCore", "snake_reward"],
        "snake_rl.envs.dataset_tracking": ["DatasetTrackingEnv"],
        "snake_rl.envs.snake_env": ["SnakeEnv"],
    },
)
