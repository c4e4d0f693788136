"""Rows of a batch split over threads, for the Numba kernels of :mod:`snake_rl.dynamics.kernels`.

The kernels release the GIL (``nogil``), so blocks of rows run in parallel on Python threads.
The thread count is torch's (``torch.set_num_threads``, the tools' ``num_threads``): one setting
for both. Rows are independent, so the split changes no bit of the result.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import torch

#: fewest rows a thread's block gets (smaller blocks cost more in hand-offs than they save)
MIN_ROWS_PER_THREAD = 4
_POOLS: dict = {}


def threads() -> int:
    """Threads the kernels split their rows over: torch's intra-op thread count."""
    return torch.get_num_threads()


def row_blocks(B: int, n: int) -> list:
    """``n`` (at most ``B // MIN_ROWS_PER_THREAD``, at least 1) contiguous slices covering ``range(B)``."""
    n = max(1, min(n, B // MIN_ROWS_PER_THREAD))
    edges = [round(i * B / n) for i in range(n + 1)]
    return [slice(edges[i], edges[i + 1]) for i in range(n)]


def run_blocks(fn: Callable[[slice], None], B: int) -> None:
    """``fn(rows)`` for every block of :func:`row_blocks` of ``B`` rows, on :func:`threads` threads."""
    blocks = row_blocks(B, threads())
    if len(blocks) == 1:
        fn(blocks[0])
        return
    n = len(blocks)
    if n not in _POOLS:
        _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="snake_rl-rows")
    for job in [_POOLS[n].submit(fn, sl) for sl in blocks]:
        job.result()


__all__ = ["MIN_ROWS_PER_THREAD", "threads", "row_blocks", "run_blocks"]
