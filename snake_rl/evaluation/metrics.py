"""Tracking-error statistics in the paper's terms, as the evaluation library names them.

They live in :mod:`snake_rl.trajectories.tracking_errors` (below the database and the evaluation
layers, both of which use them); this module re-exports them.
"""

from snake_rl.trajectories.tracking_errors import STAT_KEYS, error_stats, tip_errors

__all__ = ["STAT_KEYS", "error_stats", "tip_errors"]
