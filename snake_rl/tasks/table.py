"""Every task of the training entry point, by ``env.kind``: :data:`TASKS` (exported as
:data:`snake_rl.tasks.TASKS`), and :func:`get_task`."""

from __future__ import annotations

from snake_rl.errors import ConfigError
from snake_rl.tasks.base import Task
from snake_rl.tasks.closed_loop_tracking import ClosedLoopTrackingTask
from snake_rl.tasks.dataset_tracking import DatasetTrackingTask
from snake_rl.tasks.snake_arm import SnakeArmTask

#: Every task, by ``env.kind`` (the same kinds as :data:`snake_rl.tasks.spec.TASK_SPECS`, each task an
#: instance of its spec's class).
TASKS: dict[str, Task] = {t.name: t for t in (SnakeArmTask(), DatasetTrackingTask(), ClosedLoopTrackingTask())}


def get_task(kind: str) -> Task:
    """The task of ``env.kind`` (a :class:`ConfigError` naming the known kinds otherwise)."""
    try:
        return TASKS[kind]
    except KeyError:
        raise ConfigError(f"config field env.kind must be one of {tuple(TASKS)}, got {kind!r}") from None
