"""The database's sample keys and the episode-length check, torch-free.

The tables and :func:`check_samples_per_episode` of the layout :mod:`snake_rl.data.schema`
describes (and re-exports): the database build's config (:mod:`snake_rl.data.build_config`) checks
``action_key`` and ``samples_per_episode`` against them without importing torch or TensorDict
(``docs/benchmarks.md``, "Start-up time of the command-line tools").
"""

from __future__ import annotations

#: Per-sample vector keys of ``samples`` and their trailing size: "3" (a tip position) or "dof" (2N).
SAMPLE_VECTORS = {
    "x_des": "3",
    "x_meas": "3",
    "x_set": "3",
    "x_tip": "3",
    "q": "dof",
    "qd": "dof",
    "q_ref": "dof",
    "torque": "dof",
}
#: Per-sample scalar keys of ``samples`` (no trailing dimension).
SAMPLE_SCALARS = ("t",)
#: Integer keys of ``samples`` (int64, no trailing dimension).
SAMPLE_INDICES = ("trajectory_id", "episode_id", "sample_index")
#: Keys a transition action may be taken from.
ACTION_KEYS = ("x_set", "x_des")
#: Episode-end flags of a transition (under ``"next"``), each ``(1,)`` bool.
DONE_KEYS = ("done", "truncated", "terminated")


def check_samples_per_episode(samples_per_episode: int, n_samples: int) -> int:
    """``samples_per_episode`` must be an integer in [1, T - 1] (T samples give T - 1 transitions)."""
    if isinstance(samples_per_episode, bool) or not isinstance(samples_per_episode, int):
        raise ValueError(f"samples_per_episode must be an integer, got {samples_per_episode!r}")
    if not 1 <= samples_per_episode <= n_samples - 1:
        raise ValueError(
            f"samples_per_episode must be in [1, {n_samples - 1}] (T - 1 transitions per trajectory, "
            f"T = {n_samples} samples), got {samples_per_episode}"
        )
    return samples_per_episode
