"""Databases found by path, or built once into a cache directory and reused.

``$SNAKE_RL_CACHE`` (default ``~/.cache/snake_rl``) holds automatically built databases, one
directory per build (``pid_db_n<N>`` plus a hash of the build overrides). The build runs as
``python -m snake_rl.data.build out=DIR n_trajectories=N <overrides>`` under a file lock, so
the runs of a sweep started together build it once.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Mapping, Optional

from snake_rl.data.loading import load_database
from snake_rl.data.storage import DatabaseError, TrajectoryDatabase, is_database_dir

#: Environment variable naming the cache directory of automatically built databases.
CACHE_ENV = "SNAKE_RL_CACHE"
#: Cache directory used when ``$SNAKE_RL_CACHE`` is unset.
DEFAULT_CACHE = "~/.cache/snake_rl"


def build_overrides(overrides: Optional[Mapping]) -> list[str]:
    """``key=value`` strings of a mapping of build overrides, sorted by key."""
    return [f"{k}={v}" for k, v in sorted(dict(overrides or {}).items())]


def default_database_dir(n_trajectories: int, overrides: Optional[Mapping] = None) -> Path:
    """The cache directory of the automatic build of ``n_trajectories`` with ``overrides``."""
    root = Path(os.environ.get(CACHE_ENV) or DEFAULT_CACHE).expanduser()
    name = f"pid_db_n{int(n_trajectories)}"
    extra = build_overrides(overrides)
    if extra:
        name += "_" + hashlib.sha1(" ".join(extra).encode()).hexdigest()[:10]
    return root / name


def resolve_database(
    path: Optional[str], n_trajectories: int, overrides: Optional[Mapping] = None, build: bool = True
) -> TrajectoryDatabase:
    """The database at ``path``; with ``path=None`` the cached build (:func:`default_database_dir`),
    built first when missing and ``build``."""
    if path:
        p = Path(str(path)).expanduser()
        if not is_database_dir(p):
            what = "does not exist" if not p.exists() else ("is a file" if p.is_file() else "holds no database.json")
            raise DatabaseError(
                f"env.database: {p} {what}, so it is not a database directory (build one with "
                f"python -m snake_rl.data.build out={p})",
                check="path",
                path=p,
            )
        return load_database(p)
    p = default_database_dir(n_trajectories, overrides)
    if not is_database_dir(p):
        if not build:
            raise DatabaseError(f"no cached database at {p}", check="path", path=p)
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p.parent / f".{p.name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not is_database_dir(p):
                cmd = [
                    sys.executable,
                    "-m",
                    "snake_rl.data.build",
                    f"out={p}",
                    f"n_trajectories={int(n_trajectories)}",
                    *build_overrides(overrides),
                ]
                if subprocess.run(cmd).returncode != 0:
                    raise DatabaseError(
                        f"the automatic database build failed ({' '.join(cmd[1:])}); its message is above",
                        check="build",
                        path=p,
                    )
    return load_database(p)


_LOADED: dict[str, TrajectoryDatabase] = {}


def cached_database(
    path: Optional[str], n_trajectories: int, overrides: Optional[Mapping] = None
) -> TrajectoryDatabase:
    """:func:`resolve_database`, loaded once per process and path (evaluations reuse it)."""
    key = str(path or default_database_dir(n_trajectories, overrides))
    if key not in _LOADED:
        _LOADED[key] = resolve_database(path, n_trajectories, overrides)
    return _LOADED[key]
