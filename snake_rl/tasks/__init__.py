"""The tasks of the training entry point, one module each, listed in :data:`TASKS`.

``cfg.env.kind`` selects a task; its object holds the env config schema, the env factory, the
evaluator, the baselines and the score (:class:`~snake_rl.tasks.base.Task`). Its config part (name,
schema, range checks, options of ``python -m snake_rl.evaluation``) is a torch-free
:class:`~snake_rl.tasks.spec.TaskSpec`, listed in :data:`TASK_SPECS`, which the config schema and the
tools' parsers use without importing the task. To add a task: write its spec in
:mod:`snake_rl.tasks.spec` (one line in ``TASK_SPECS``), ``snake_rl/tasks/<name>.py`` with a class
subclassing the spec and ``Task``, add an instance to ``TASKS`` (:mod:`snake_rl.tasks.table`), and
write ``conf/env/<name>.yaml`` (``defaults: [<name>_schema, _self_]``); see ``docs/architecture.md``.

The names are imported from their modules at first use (:mod:`snake_rl.lazy`): ``import
snake_rl.tasks.spec`` imports no task.
"""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.tasks.table": ["TASKS", "get_task"],
        "snake_rl.tasks.base": ["Task", "Evaluation", "eval_seed", "EVAL_SEED_OFFSET"],
        "snake_rl.tasks.spec": ["TaskSpec", "TASK_SPECS", "EnvConfig", "get_spec"],
    },
)
