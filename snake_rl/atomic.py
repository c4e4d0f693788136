"""Atomic file writes: write a temporary file in the target's folder, then rename it onto the
target, so a failed or killed command leaves either the old file or the new one, never half of one."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Union

PathLike = Union[str, os.PathLike]


@contextmanager
def replacing(path: PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is fsynced and renamed onto ``path``,
    on an exception it is removed and ``path`` is untouched."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp.{os.getpid()}")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with replacing(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def save_figure(fig, path: PathLike, **savefig_kw) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format from the target's suffix)."""
    fmt = savefig_kw.pop("format", Path(path).suffix.lstrip(".") or None)
    with replacing(path) as tmp:
        fig.savefig(tmp, format=fmt, **savefig_kw)
    return Path(path)
