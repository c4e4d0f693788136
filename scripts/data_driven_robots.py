#!/usr/bin/env python
"""Closed-loop results of several data-driven runs on several robots, as one table: mean ± std over the runs.

    python scripts/data_driven_robots.py RUN_DIR [RUN_DIR ...] [--robots 0 1 2] [--out FILE.md]

Every RUN_DIR is a run of the same experiment on the same database with another training seed. For
each run and robot (the database's kind of plant drawn with that seed; the database's own seed is the
training robot, any other a held-out robot) it runs ``python -m snake_rl.evaluation RUN_DIR --plant R
--out RUN_DIR/closed_loop_plant<R>.md`` unless that file's JSON exists, then pools the methods' mean
true-tip error over the held-out paths: per robot and method, the mean ± population std over the runs
of the error (mm) and of its ratio to the same robot's PID. Methods that do not depend on the run (the
PID, the calibrated PID, the integrator) come out the same for every run up to the tracker noise.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path


def evaluation(run: Path, robot: int) -> dict:
    """The evaluation JSON of ``run`` on ``robot`` (runs the evaluation when it is missing)."""
    md = run / f"closed_loop_plant{robot}.md"
    js = md.with_suffix(".json")
    if not js.is_file():
        cmd = [sys.executable, "-m", "snake_rl.evaluation", str(run), "--plant", str(robot), "--out", str(md)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(js.read_text())


def table(results: dict, robots: list) -> str:
    """Markdown: one row per robot and method."""
    lines = [
        "| robot | method | mean tip error (mm) | / PID | runs |",
        "|---|---|---:|---:|---:|",
    ]
    for robot in robots:
        runs = results[robot]
        methods = list(runs[0]["methods"])
        for m in methods:
            err = [1e3 * r["methods"][m]["mean_error"] for r in runs]
            ratio = [r["methods"][m]["mean_error"] / r["methods"]["pid"]["mean_error"] for r in runs]
            lines.append(
                f"| {robot} | {m} | {statistics.fmean(err):.2f} ± {statistics.pstdev(err):.2f} | "
                f"{statistics.fmean(ratio):.3f} ± {statistics.pstdev(ratio):.3f} | {len(runs)} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--robots", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = p.parse_args(argv)
    results = {r: [evaluation(run, r) for run in args.runs] for r in args.robots}
    text = table(results, args.robots)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
