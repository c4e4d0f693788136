"""Evaluation of controllers, learned and classical: error statistics, greedy rollouts, regulation
metrics and plant conditions (model-based), data-set error (the paper's Tables 2/3, Figure 12),
closed-loop tracking of set-point methods on one robot (:mod:`~snake_rl.evaluation.tracking`, shared by
the database tasks) and under model mismatch (:mod:`~snake_rl.evaluation.mismatch`). A library: the tasks (:mod:`snake_rl.tasks`)
compose it; ``python -m snake_rl.evaluation`` is the command-line tool (:mod:`snake_rl.cli.evaluate`).

The names are imported from their modules at first use (:mod:`snake_rl.lazy`)."""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.evaluation.mismatch": [
            "MISMATCH_CONDITIONS",
            "Condition",
            "closed_loop_table",
            "compare_closed_loop",
        ],
        "snake_rl.evaluation.tracking": ["compare_methods", "methods_table", "run_methods", "load_trajectory_file"],
        "snake_rl.evaluation.dataset": ["DatasetEval", "apply_actor", "evaluate_dataset", "plot_dataset_eval"],
        "snake_rl.evaluation.metrics": ["STAT_KEYS", "error_stats", "tip_errors"],
        "snake_rl.evaluation.regulation": [
            "PLANT_CONDITIONS",
            "PlantCondition",
            "plant_conditions",
            "plant_conditions_table",
            "regulation_metrics",
        ],
        "snake_rl.evaluation.rollouts": ["first_episode_mask", "first_episode_rewards", "greedy_rollout"],
    },
)
