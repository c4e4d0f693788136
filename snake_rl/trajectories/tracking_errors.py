"""Tracking-error statistics in the paper's terms: how far a tip is from its desired trajectory.

Below both the database (:mod:`snake_rl.data.database_report`: the PID's own error) and the
evaluation library (:mod:`snake_rl.evaluation`, which re-exports these as
:mod:`snake_rl.evaluation.metrics`), so neither imports the other for them.

The paper's Tables 2 and 3 give, per controller, the "Average" Euclidean tip error and an "MSE".
Its MSE figures are far below the square of its averages (PID: average 0.0119 m, MSE 2.543e-5 m^2,
while 0.0119^2 = 1.4e-4), so the paper's "MSE" is the mean squared deviation of the error from its
mean, i.e. the error's variance (its fluctuation). :func:`error_stats` reports both that
(``error_var``, the paper's MSE) and the true mean squared error (``mse``).
"""

from __future__ import annotations

import torch

STAT_KEYS = ("mean_error", "error_var", "mse", "rmse", "max_error", "n_samples")


def tip_errors(position: torch.Tensor, desired: torch.Tensor) -> torch.Tensor:
    """Euclidean distances ``|position - desired|`` over the last dim (size 3)."""
    if position.shape != desired.shape or position.shape[-1] != 3:
        raise ValueError(
            f"position and desired must have the same shape (..., 3), got {tuple(position.shape)} and {tuple(desired.shape)}"
        )
    return torch.linalg.vector_norm(position - desired, dim=-1)


def error_stats(errors: torch.Tensor) -> dict[str, float]:
    """Statistics of a set of non-negative tracking errors (any shape, all samples pooled).

    Returns:
        ``mean_error`` (the paper's "Average"), ``error_var`` (the paper's "MSE": the population
        variance of the error), ``mse`` (mean of the squared error = mean^2 + var), ``rmse``,
        ``max_error`` and ``n_samples``.
    """
    e = errors.detach().reshape(-1).to(torch.float64)
    if e.numel() == 0:
        raise ValueError("errors is empty: nothing to evaluate")
    if not bool(torch.isfinite(e).all()):
        raise ValueError("errors contain non-finite values")
    mean = e.mean()
    mse = (e * e).mean()
    return {
        "mean_error": float(mean),
        "error_var": float(((e - mean) ** 2).mean()),
        "mse": float(mse),
        "rmse": float(mse.sqrt()),
        "max_error": float(e.max()),
        "n_samples": int(e.numel()),
    }
