"""Evaluation of controllers, learned and classical: error statistics, greedy rollouts, regulation
metrics and plant conditions (model-based), data-set error (the paper's Tables 2/3, Figure 12) and
closed-loop tracking under model mismatch (data-driven). A library: the tasks (:mod:`snake_rl.tasks`)
compose it; ``python -m snake_rl.evaluation`` is the command-line tool (:mod:`snake_rl.cli.evaluate`)."""

from snake_rl.evaluation.closed_loop import MISMATCH_CONDITIONS, Condition, closed_loop_table, compare_closed_loop
from snake_rl.evaluation.dataset import DatasetEval, apply_actor, evaluate_dataset, plot_dataset_eval
from snake_rl.evaluation.metrics import STAT_KEYS, error_stats, tip_errors
from snake_rl.evaluation.regulation import (
    PLANT_CONDITIONS,
    PlantCondition,
    plant_conditions,
    plant_conditions_table,
    regulation_metrics,
)
from snake_rl.evaluation.rollouts import first_episode_mask, first_episode_rewards, greedy_rollout

__all__ = [
    "STAT_KEYS",
    "error_stats",
    "tip_errors",
    "DatasetEval",
    "apply_actor",
    "evaluate_dataset",
    "plot_dataset_eval",
    "Condition",
    "MISMATCH_CONDITIONS",
    "compare_closed_loop",
    "closed_loop_table",
    "PlantCondition",
    "PLANT_CONDITIONS",
    "plant_conditions",
    "plant_conditions_table",
    "regulation_metrics",
    "greedy_rollout",
    "first_episode_mask",
    "first_episode_rewards",
]
