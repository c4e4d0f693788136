"""Evaluation of learned controllers: data-set error (the paper's Tables 2/3, Figure 12),
closed-loop tracking on held-out trajectories and under model mismatch."""

from snake_rl.evaluation.closed_loop import DEFAULT_CONDITIONS, Condition, closed_loop_table, compare_closed_loop
from snake_rl.evaluation.dataset import DatasetEval, apply_actor, evaluate_dataset, plot_dataset_eval
from snake_rl.evaluation.metrics import STAT_KEYS, error_stats, tip_errors

__all__ = [
    "STAT_KEYS",
    "error_stats",
    "tip_errors",
    "DatasetEval",
    "apply_actor",
    "evaluate_dataset",
    "plot_dataset_eval",
    "Condition",
    "DEFAULT_CONDITIONS",
    "compare_closed_loop",
    "closed_loop_table",
]
