"""The tasks of the training entry point, one module each, listed in :data:`TASKS`.

``cfg.env.kind`` selects a task; its object holds the env config schema, the env factory, the
evaluator, the baselines and the score (:class:`~snake_rl.tasks.base.Task`). To add a task: write
``snake_rl/tasks/<name>.py`` with a ``Task`` subclass, add an instance below, and write
``conf/env/<name>.yaml`` (``defaults: [<name>_schema, _self_]``); see ``docs/architecture.md``.
"""

from __future__ import annotations

from snake_rl.errors import ConfigError
from snake_rl.tasks.base import EVAL_SEED_OFFSET, EnvConfig, Task, eval_seed
from snake_rl.tasks.dataset_tracking import DatasetTrackingTask
from snake_rl.tasks.snake_arm import SnakeArmTask

#: Every task, by ``env.kind``.
TASKS: dict[str, Task] = {t.name: t for t in (SnakeArmTask(), DatasetTrackingTask())}


def get_task(kind: str) -> Task:
    """The task of ``env.kind`` (a :class:`ConfigError` naming the known kinds otherwise)."""
    try:
        return TASKS[kind]
    except KeyError:
        raise ConfigError(f"config field env.kind must be one of {tuple(TASKS)}, got {kind!r}") from None


__all__ = ["TASKS", "Task", "EnvConfig", "get_task", "eval_seed", "EVAL_SEED_OFFSET"]
