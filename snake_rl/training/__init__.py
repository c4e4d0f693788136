"""Training: the loop, its envs, logging, checkpoints and figures."""

from snake_rl.training.envs import make_base_env, make_env
from snake_rl.training.loop import Trainer, train

__all__ = ["Trainer", "make_base_env", "make_env", "train"]
