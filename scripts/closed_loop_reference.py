#!/usr/bin/env python
"""The torch path's 100 s closed loops on the realistic robot, saved as the compiled kernel's reference.

Writes ``tests/data/closed_loop_reference.npz`` (``tests/test_compiled_loop.py`` compares the
compiled backend against it). The rows (``tests/closed_loop_rows.py``): the paper circle and one
random spline, each under every plant effect but the encoder quantisation, under each effect
alone, and under every effect; the realistic robot 0 (``PlantConfig()``), the joint PID on the
nominal model, 100 s at 0.01 s, recorded every second. The torch path takes minutes here, which is
why its result is stored rather than recomputed in the suite; the suite re-runs both paths for 1 s.

``--quantisation``: instead, the two measurements behind the quantised rows' tolerance
(docs/benchmarks.md, "The closed loop"): (1) the torch path against itself with the robot's
forward dynamics by Cholesky and by the articulated-body algorithm, sample by sample over
``--seconds``; (2) the spread of the 100 s tracking statistics of the compiled path when the start
posture moves by ``--jitter`` rad (round-off size), over ``--draws`` draws.

    python scripts/closed_loop_reference.py                  # rewrites tests/data/closed_loop_reference.npz
    python scripts/closed_loop_reference.py --quantisation   # prints the two measurements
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

QUANTISED = ("quantisation", "all")


def first_parting(a, b, labels, tol: float = 1e-9) -> list[str]:
    """Per row: the first sample time where the tips of ``a`` and ``b`` differ by more than ``tol``."""
    t = a["t"][0].numpy()
    d = (a["x_tip"] - b["x_tip"]).abs().amax(-1).numpy()
    out = []
    for i, label in enumerate(labels):
        bad = np.nonzero(d[i] > tol)[0]
        when = f"{t[bad[0]]:.2f} s" if bad.size else f"not within {t[-1]:.1f} s"
        out.append(f"{label}: tips part by > {tol:g} m at {when} (largest {d[i].max():.2e} m)")
    return out


def quantisation(args) -> None:
    a, labels = run_rows("torch", args.seconds, sample_dt=0.01, algorithm="cholesky", only=QUANTISED)
    b, _ = run_rows("torch", args.seconds, sample_dt=0.01, algorithm="aba", only=QUANTISED)
    print(f"torch path, Cholesky against articulated-body dynamics, {args.seconds} s:")
    for line in first_parting(a, b, labels):
        print("  " + line)
    stats = {}
    for k in range(args.draws):
        jitter = 0.0 if k == 0 else args.jitter
        td, labels = run_rows("compiled", DURATION, only=QUANTISED, q0_jitter=(jitter, k))
        err = (td["x_tip"] - td["x_des"]).norm(dim=-1).numpy()
        for i, label in enumerate(labels):
            stats.setdefault(label, []).append((err[i].mean(), err[i].max()))
    print(f"compiled path, 100 s, start posture moved by {args.jitter:g} rad ({args.draws} draws, draw 0 unmoved):")
    for label, rows in stats.items():
        m, x = np.array(rows).T * 1e3
        print(
            f"  {label}: mean {m.min():.4f}-{m.max():.4f} mm (spread {100 * (m.max() - m.min()) / m.mean():.1f} %), "
            f"max {x.min():.4f}-{x.max():.4f} mm (spread {100 * (x.max() - x.min()) / x.mean():.1f} %)"
        )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "tests" / "data" / "closed_loop_reference.npz"))
    p.add_argument("--quantisation", action="store_true", help="the two measurements of the module docstring")
    p.add_argument("--seconds", type=float, default=3.0, help="with --quantisation: torch against itself, s")
    p.add_argument("--jitter", type=float, default=1e-14, help="with --quantisation: start posture change, rad")
    p.add_argument("--draws", type=int, default=5, help="with --quantisation: start postures")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.quantisation:
        quantisation(args)
        return 0
    td, labels = run_rows("torch", DURATION, progress=True)
    out = {k: td[k].numpy() for k in KEYS}
    np.savez_compressed(args.out, labels=np.array(labels), **out)
    print(f"wrote {args.out}: {len(labels)} rows x {td.shape[1]} samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
