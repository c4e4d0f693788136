#!/usr/bin/env python
"""Seeds of closed-loop runs side by side: mean ± std per method, / PID, against a reference method.

    python scripts/offline_residual_seeds.py --peers SRC --reference NAME SRC [SRC ...]
        --method NAME SRC [SRC ...] [--method ...] [--robot R] [--out FILE.md]

A SRC is a run directory (its ``closed_loop_plant<R>.json``, written by ``python -m
snake_rl.evaluation RUN --plant R --out RUN/closed_loop_plant<R>.md``) or a closed-loop JSON file
of that layout (``scripts/data_driven_peers.py``'s ``zeroshot/<R>_default.json``), optionally
followed by ``#KEY``: the entry of its ``methods`` to read (default ``online``, the learned residual
corrector of a closed-loop tracking run, however it learned). Each ``--method`` group lists one
method's seeds; ``--reference`` is the method the others are compared to (the online corrector);
``--peers SRC``: a JSON holding ``pid`` (and ``calibrated``, ``integrator``: listed as one-value
rows). Prints

    method | seeds | mean ± std (mm) | per seed (mm) | x PID | / reference

mean over seeds, population std, ``/ reference`` the ratio of the means, written ``tie`` beside it
where the intervals mean ± std of the row and the reference overlap (one-value rows: std 0).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

PEERS = ("pid", "calibrated", "integrator")
DEFAULT_KEY = "online"


def read_error(src: str, robot: int) -> float:
    """The pooled mean tip error (m) of ``SRC[#KEY]`` on robot ``robot``."""
    path, _, key = src.partition("#")
    p = Path(path)
    if p.is_dir():
        p = p / f"closed_loop_plant{robot}.json"
    if not p.is_file():
        raise SystemExit(f"{src}: no closed-loop JSON at {p}")
    methods = json.loads(p.read_text())["methods"]
    key = key or DEFAULT_KEY
    if key not in methods:
        raise SystemExit(f"{src}: no method {key!r} in {p} (has {sorted(methods)})")
    return float(methods[key]["mean_error"])


def summary(values: list[float]) -> tuple[float, float]:
    """Mean and population std (0 for one value)."""
    return statistics.fmean(values), (statistics.pstdev(values) if len(values) > 1 else 0.0)


def overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether the intervals mean ± std of ``a`` and ``b`` overlap."""
    return abs(a[0] - b[0]) <= a[1] + b[1]


def row(name: str, values: list[float], pid: float, ref: tuple[float, float] | None) -> str:
    """A table row; ``ref`` None: the reference's own row."""
    m, s = summary(values)
    ratios = [v / pid for v in values]
    rm, rs = summary(ratios)
    per = ", ".join(f"{1e3 * v:.2f}" for v in values)
    vs = "-" if ref is None else f"{m / ref[0]:.2f}" + (" (tie)" if overlap((m, s), ref) else "")
    return f"| {name} | {len(values)} | {1e3 * m:.2f} ± {1e3 * s:.2f} | {per} | {rm:.3f} ± {rs:.3f} | {vs} |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--peers", required=True, metavar="SRC", help="a closed-loop JSON or run with pid")
    p.add_argument("--reference", nargs="+", required=True, metavar="NAME SRC")
    p.add_argument("--method", nargs="+", action="append", default=[], metavar="NAME SRC")
    p.add_argument("--robot", type=int, default=0, help="plant seed of the evaluations (default 0)")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    groups = [args.reference, *args.method]
    for g in groups:
        if len(g) < 2:
            p.error(f"a group needs NAME and at least one SRC, got {g}")
    peer_path = args.peers.partition("#")[0]
    pid = read_error(f"{peer_path}#pid", args.robot)
    ref_name, *ref_srcs = args.reference
    ref = summary([read_error(s, args.robot) for s in ref_srcs])
    lines = [
        f"robot {args.robot}; / {ref_name}: ratio of the means, tie where the mean ± std intervals overlap",
        "",
        f"| method | seeds | mean ± std (mm) | per seed (mm) | x PID | / {ref_name} |",
        "|---|---:|---:|---|---:|---:|",
    ]
    for m in PEERS:
        try:
            v = read_error(f"{peer_path}#{m}", args.robot)
        except SystemExit:
            continue
        lines.append(row(m, [v], pid, ref))
    for i, (name, *srcs) in enumerate(groups):
        lines.append(row(name, [read_error(s, args.robot) for s in srcs], pid, None if i == 0 else ref))
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
