"""The PID trajectory database: build (``python -m snake_rl.data.build``), storage, replay, export, report.

See ``docs/data.md`` for the on-disk layout and the transition layout the offline learners read.

The names are imported from their modules at first use (:mod:`snake_rl.lazy`).
"""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.data.loading": ["load_database", "read_metadata"],
        "snake_rl.data.replay": ["make_replay_buffer", "transitions_view"],
        "snake_rl.data.schema": ["episode_slices", "make_transitions", "reslice_episodes"],
        "snake_rl.data.storage": ["DatabaseError", "TrajectoryDatabase", "write_database"],
    },
)
