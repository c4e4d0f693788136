"""The paper's "more data, better control": closed-loop held-out error against database size.

    python scripts/data_driven_data_size.py DB OUT_DIR [--sizes 1 2 4 8 16 32] [--experiment data_driven_extended]
        [--episodes 1000] [--jobs 2]

DB is a database with at least max(--sizes) rows (one more keeps a database row held out for the
trainings' own evaluation; e.g. ``python -m snake_rl.data.build out=DB
n_trajectories=32 plant=realistic controller=pid failures.max_tip_error=0.2``). For every size N a
corrector is trained on rows 0..N-1 (``env.train_trajectories``; the other rows held out) into
``OUT_DIR/n<N>`` (``--jobs`` trainings at a time, one torch thread each), then every corrector runs in
ONE batched closed loop on the shipped held-out trajectories on the database's robot beside the PID
and the calibrated PID (calibrated on the largest size's rows), via ``scripts/data_driven_closed_loop.py``.
Writes ``OUT_DIR/data_size.md`` (table), ``data_size.png`` (figure) and ``data_size.json`` (with the
CPU seconds of every training and of the closed loop).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("db", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    p.add_argument("--experiment", default="data_driven_extended")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seeds", type=int, default=1, help="tracker-noise draws per held-out trajectory")
    args = p.parse_args(argv)
    from snake_rl.data.loading import load_database

    n_rows = load_database(args.db).n_trajectories
    if min(args.sizes) < 1 or max(args.sizes) > n_rows:
        raise SystemExit(
            f"--sizes must lie in [1, {n_rows}] (the rows of {args.db}; build a larger database for more), "
            f"got {sorted(args.sizes)}"
        )
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be an integer >= 1, got {args.jobs}")
    args.out.mkdir(parents=True, exist_ok=True)
    sizes = sorted(set(args.sizes), reverse=True)  # the largest first: its rows calibrate the baseline

    def train(n: int) -> tuple[float, float]:
        """(wall s, CPU s of the training process) of size n; (0, 0) when its run already exists."""
        run = args.out / f"n{n}"
        if (run / "checkpoints" / "last.pt").is_file():
            return 0.0, 0.0
        t0 = time.perf_counter()
        rows = "[" + ",".join(str(i) for i in range(n)) + "]"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "snake_rl.train",
                f"+experiment={args.experiment}",
                f"env.database={args.db}",
                f"env.train_trajectories={rows}",
                "env.heldout_trajectories=null",
                f"train.episodes={args.episodes}",
                f"train.eval_at=[{args.episodes}]",
                "train.progress=false",
                "train.plots=false",
                f"hydra.run.dir={run}",
            ],
            stdout=subprocess.DEVNULL,
        )
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage (exact with --jobs > 1 too)
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            raise SystemExit(f"training of size {n} failed (exit {proc.returncode}); its message is above")
        return time.perf_counter() - t0, usage.ru_utime + usage.ru_stime

    with ThreadPoolExecutor(args.jobs) as pool:
        times = dict(zip(sizes, pool.map(train, sizes)))
    walls = {n: w for n, (w, _) in times.items()}
    cpus = {n: c for n, (_, c) in times.items()}
    print("trained:", {n: f"{w:.0f} s wall, {cpus[n]:.0f} s CPU" for n, w in walls.items()}, flush=True)
    here = Path(__file__).resolve().parent
    subprocess.run(
        [
            sys.executable,
            str(here / "data_driven_closed_loop.py"),
            *[str(args.out / f"n{n}") for n in sizes],
            "--seeds",
            str(args.seeds),
            "--out",
            str(args.out / "closed_loop.md"),
        ],
        check=True,
    )
    res = json.loads((args.out / "closed_loop.json").read_text())
    robot = next(k for k in res if k != "calibration")
    m = res[robot]["methods"]
    pid, cal = m["pid"]["mean_error"], m["calibrated"]["mean_error"]
    table = [
        "| trajectories in the database | corrector mean (mm) | / PID | calibrated+corrector mean (mm) | / calibrated PID |",
        "|---:|---:|---:|---:|---:|",
    ]
    pts = []
    for n in sorted(sizes):
        c, cc = m[f"corrector[n{n}]"]["mean_error"], m[f"calibrated+corrector[n{n}]"]["mean_error"]
        pts.append((n, c, cc))
        table.append(f"| {n} | {1e3 * c:.3f} | {c / pid:.3f} | {1e3 * cc:.3f} | {cc / cal:.3f} |")
    timing = res[robot].get("timing", {})
    table.append(
        f"\nPID alone: {1e3 * pid:.3f} mm; calibrated PID (calibrated on {max(sizes)} rows): {1e3 * cal:.3f} mm. "
        f"Training CPU s per size: {', '.join(f'{n}: {cpus[n]:.0f}' for n in sorted(sizes))} (0: an existing run); "
        f"closed loop: {timing.get('cpu_s', float('nan')):.0f} s CPU for {timing.get('rows', '?')} rows"
    )
    (args.out / "data_size.md").write_text("\n".join(table) + "\n")
    (args.out / "data_size.json").write_text(
        json.dumps(
            {
                "sizes": pts,
                "pid": pid,
                "calibrated": cal,
                "train_wall_s": walls,
                "train_cpu_s": cpus,
                "closed_loop": timing,
            },
            indent=2,
        )
    )
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 3.8))
    ax = fig.subplots()
    ax.semilogx([n for n, _, _ in pts], [1e3 * c for _, c, _ in pts], "o-", base=2, label="PID + corrector")
    ax.semilogx([n for n, _, _ in pts], [1e3 * c for _, _, c in pts], "s-", base=2, label="calibrated PID + corrector")
    ax.axhline(1e3 * pid, color="k", ls="--", label="PID")
    ax.axhline(1e3 * cal, color="g", ls=":", label="calibrated PID")
    ax.set_xlabel("trajectories in the database")
    ax.set_ylabel("held-out mean tip error (mm)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "data_size.png", dpi=100)
    print("\n".join(table))


if __name__ == "__main__":
    main()
