"""The PID trajectory database: build (``python -m snake_rl.data.build``), storage, replay, export, report.

See ``docs/data.md`` for the on-disk layout and the transition layout the offline learners read.
"""

from snake_rl.data.loading import load_database, read_metadata
from snake_rl.data.replay import make_replay_buffer, transitions_view
from snake_rl.data.schema import episode_slices, make_transitions, reslice_episodes
from snake_rl.data.storage import DatabaseError, TrajectoryDatabase, write_database

__all__ = [
    "DatabaseError",
    "TrajectoryDatabase",
    "load_database",
    "read_metadata",
    "write_database",
    "make_replay_buffer",
    "transitions_view",
    "episode_slices",
    "make_transitions",
    "reslice_episodes",
]
