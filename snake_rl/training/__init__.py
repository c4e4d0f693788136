"""Training framework: env factory and registries, loop, logging, checkpoints, figures, evaluation."""

from snake_rl.training.envs import (episode_steps, make_base_env, make_env, offline_data, register_env,
                                    register_offline_data)
from snake_rl.training.evaluation import evaluate, register_evaluator
from snake_rl.training.loop import Trainer, train

__all__ = ["Trainer", "episode_steps", "evaluate", "make_base_env", "make_env", "offline_data", "register_env",
           "register_evaluator", "register_offline_data", "train"]
