"""A full disk (or an exhausted quota) while a run writes its files: an expected error, not a bug.

Nothing is lost when it happens: checkpoints are replaced atomically (:func:`snake_rl.training.checkpoint.save_atomic`),
so ``checkpoints/last.pt`` is the previous good one, and ``resume=true`` continues from it once there is
space again (the rows logged after it are cut on resume). :func:`disk_full_error` turns the exception
into a :class:`DiskFullError`: one line naming the file that could not be written and what to do.
"""

from __future__ import annotations

import errno
import os
from contextlib import contextmanager
from typing import Iterator, Optional

from snake_rl.errors import UserError

#: ``errno`` values of a write that failed for want of space: no space left, disk quota exceeded.
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


class DiskFullError(UserError):
    """A run's file could not be written: no space left on its device (or the quota is exhausted)."""


def disk_full_cause(exc: BaseException) -> Optional[OSError]:
    """The ``OSError`` with a disk-full ``errno`` in ``exc``'s chain (``exc`` itself, its ``__cause__``
    or ``__context__``, ...), or None. ``torch.save`` reports a full disk as a ``RuntimeError`` raised
    while handling the ``OSError``."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


@contextmanager
def writing(path: str) -> Iterator[None]:
    """Inside, a write that fails for want of space raises ``OSError(ENOSPC or EDQUOT, ..., path)``: the
    file the run was writing is named (not its temporary file), also where the library that failed
    (``torch.save``, a buffered ``flush``) names none."""
    try:
        yield
    except Exception as exc:
        cause = disk_full_cause(exc)
        if cause is None:
            raise
        raise OSError(cause.errno, os.strerror(cause.errno), str(path)) from exc


def disk_full_error(exc: BaseException, run_dir: str) -> Optional[DiskFullError]:
    """A :class:`DiskFullError` for ``exc`` if a full disk caused it, else None. The message names the file
    (or ``run_dir`` when the failing library did not say which), and says whether ``resume=true`` can
    continue (it can once ``run_dir/checkpoints/last.pt`` exists)."""
    cause = disk_full_cause(exc)
    if cause is None:
        return None
    what = "no space left on the device" if cause.errno == errno.ENOSPC else "disk quota exceeded"
    name = getattr(exc, "filename", None) or cause.filename
    where = f"writing {name}" if name else f"writing a file of the run directory {run_dir}"
    last = os.path.join(run_dir, "checkpoints", "last.pt")
    if os.path.exists(last):
        todo = (
            f"free some space, then run the same command with resume=true (and hydra.run.dir={run_dir}): "
            f"it continues from {last}"
        )
    else:
        todo = f"no checkpoint was written yet: free some space, remove {run_dir} and start the run again"
    return DiskFullError(f"{what} {where}; {todo}")


__all__ = ["DISK_FULL_ERRNOS", "DiskFullError", "disk_full_cause", "disk_full_error", "writing"]
