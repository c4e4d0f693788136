#!/usr/bin/env python
"""The torch path's 100 s closed loops on the realistic robot, saved as the compiled kernel's reference.

Writes ``tests/data/closed_loop_reference.npz`` (``tests/test_compiled_loop.py`` compares the
compiled backend against it). The rows (:func:`reference_rows`): the paper circle and one random
spline, each under every plant effect but the encoder quantisation, under each effect alone, and
under every effect; the realistic robot 0 (``PlantConfig()``), the joint PID on the nominal
model, 100 s at 0.01 s, recorded every second. The torch path takes minutes here, which is why its
result is stored rather than recomputed in the suite; the suite re-runs both paths for 1 s live.

    python scripts/closed_loop_reference.py            # rewrites tests/data/closed_loop_reference.npz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.closed_loop_rows import DURATION, KEYS, run_rows  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "tests" / "data" / "closed_loop_reference.npz"))
    p.add_argument(
        "--algorithm",
        default="cholesky",
        choices=["cholesky", "aba"],
        help="the robot's forward dynamics on the torch path (aba: the same loop with other round-off)",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    # aba: the rows under quantisation only, for the spread of their statistics between two
    # equivalent implementations (docs/benchmarks.md)
    only = ("quantisation", "all") if args.algorithm == "aba" else ()
    td, labels = run_rows("torch", DURATION, progress=True, algorithm=args.algorithm, only=only)
    out = {k: td[k].numpy() for k in KEYS}
    np.savez_compressed(args.out, labels=np.array(labels), **out)
    print(f"wrote {args.out}: {len(labels)} rows x {td.shape[1]} samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
