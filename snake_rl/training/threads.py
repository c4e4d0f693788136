"""torch's CPU threads of a training process, set in one place.

:func:`set_threads` is the only call in the training layer that sets them: the
:class:`~snake_rl.training.Trainer` calls it once, in its set-up, after the data it needs exist
(the database build sets its own count for its simulation and restores it,
:func:`snake_rl.data.build.simulate`) and before the envs, the agent and the collector. Nothing sets
them again: no evaluation changes them (they open no multi-process TorchRL env, whose ``close()``
would raise the count), and the loop warns if one does (:func:`check_threads`). The process keeps
the count after the run; a tool that embeds :func:`~snake_rl.training.train` and wants its own back
saves and restores it itself.
"""

from __future__ import annotations

import warnings

import torch


def set_threads(num_threads: int) -> int:
    """Set torch's intra-op threads to ``num_threads`` (0: torch's default, left as it is); returns
    the count the run then has."""
    n = int(num_threads)
    if n > 0 and torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return torch.get_num_threads()


def check_threads(expected: int, what: str) -> bool:
    """Warn (:class:`RuntimeWarning`, naming ``what``) when torch's thread count is no longer
    ``expected``; it is not set back. Returns whether it is unchanged."""
    now = torch.get_num_threads()
    if now == expected:
        return True
    warnings.warn(
        f"{what} changed torch's intra-op thread count from {expected} to {now}; the run goes on with "
        f"{now} (snake_rl sets it once per process, snake_rl.training.threads)",
        RuntimeWarning,
        stacklevel=2,
    )
    return False
