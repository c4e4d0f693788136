"""The paper's "more data, better control": closed-loop held-out error against database size.

    python scripts/data_driven_data_size.py DB OUT_DIR [--sizes 1 2 4 8 16 32] [--train-seeds 0 1 2]
        [--experiment data_driven_extended] [--episodes 1000] [--jobs 2]

DB is a database with at least max(--sizes) rows (one more keeps a database row held out for the
trainings' own evaluation; e.g. ``python -m snake_rl.data.build out=DB
n_trajectories=32 plant=realistic controller=pid failures.max_tip_error=0.2``). For every size N and
training seed S a corrector is trained on rows 0..N-1 (``env.train_trajectories``; the other rows held
out) into ``OUT_DIR/n<N>_s<S>`` (``--jobs`` trainings at a time, one torch thread each), then every
corrector runs in ONE batched closed loop on the shipped held-out trajectories on the database's robot
beside the PID, the calibrated PID (calibrated on the largest size's rows) and, for every size, the PID
calibrated on that size's rows alone (the classical method's own data-size curve), via
``scripts/data_driven_closed_loop.py --calibrate-each``. Writes ``OUT_DIR/data_size.md`` (table, mean
± sample std (n - 1) over the training seeds; the project's other tables use the population std),
``data_size.png`` (figure) and ``data_size.json`` (with the CPU seconds of every training and of the
closed loop).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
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
    p.add_argument("--train-seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds per size")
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
    if len(set(args.train_seeds)) != len(args.train_seeds) or min(args.train_seeds) < 0:
        raise SystemExit(f"--train-seeds must be distinct integers >= 0, got {args.train_seeds}")
    args.out.mkdir(parents=True, exist_ok=True)
    sizes = sorted(set(args.sizes), reverse=True)  # the largest first: its rows calibrate the baseline
    seeds = list(args.train_seeds)
    jobs = [(n, sd) for n in sizes for sd in seeds]
    name = lambda n, sd: f"n{n}_s{sd}"  # noqa: E731

    def train(job: tuple[int, int]) -> tuple[float, float]:
        """(wall s, CPU s of the training process) of one (size, seed); (0, 0) when its run already exists."""
        n, sd = job
        run = args.out / name(n, sd)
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
                f"seed={sd}",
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
            raise SystemExit(f"training of size {n}, seed {sd} failed (exit {proc.returncode}); its message is above")
        return time.perf_counter() - t0, usage.ru_utime + usage.ru_stime

    with ThreadPoolExecutor(args.jobs) as pool:
        times = dict(zip(jobs, pool.map(train, jobs)))
    cpus = {name(*j): round(c) for j, (_, c) in times.items()}
    walls = {name(*j): round(w) for j, (w, _) in times.items()}
    print("trained (CPU s):", cpus, flush=True)
    here = Path(__file__).resolve().parent
    subprocess.run(
        [
            sys.executable,
            str(here / "data_driven_closed_loop.py"),
            *[str(args.out / name(*j)) for j in jobs],
            "--calibrate-each",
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

    def stats(key: str, n: int) -> tuple[float, float]:
        """(mean, sample std) of ``key``'s mean error over the training seeds of size ``n``."""
        vals = [m[f"{key}[{name(n, sd)}]"]["mean_error"] for sd in seeds]
        return statistics.mean(vals), statistics.stdev(vals) if len(vals) > 1 else 0.0

    table = [
        f"| trajectories in the database | corrector mean ± std (mm, {len(seeds)} seeds) | / PID "
        "| calibrated+corrector mean ± std (mm) | / calibrated PID | PID calibrated on these rows (mm) | / PID |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    pts = []
    for n in sorted(sizes):
        (c, cs), (cc, ccs) = stats("corrector", n), stats("calibrated+corrector", n)
        # the largest size's calibration is the `calibrated` baseline itself
        own = m.get(f"calibrated[{name(n, seeds[0])}]", m["calibrated"] if n == max(sizes) else None)
        ce = own["mean_error"]
        pts.append({"n": n, "corrector": [c, cs], "calibrated+corrector": [cc, ccs], "calibrated": ce})
        table.append(
            f"| {n} | {1e3 * c:.3f} ± {1e3 * cs:.3f} | {c / pid:.3f} | {1e3 * cc:.3f} ± {1e3 * ccs:.3f} | "
            f"{cc / cal:.3f} | {1e3 * ce:.3f} | {ce / pid:.3f} |"
        )
    timing = res[robot].get("timing", {})
    table.append(
        f"\nPID alone: {1e3 * pid:.3f} mm; calibrated PID (calibrated on {max(sizes)} rows): {1e3 * cal:.3f} mm. "
        f"Training CPU s per run: {', '.join(f'{k}: {v}' for k, v in sorted(cpus.items()))} (0: an existing run); "
        f"closed loop: {timing.get('cpu_s', float('nan')):.0f} s CPU for {timing.get('rows', '?')} rows"
    )
    (args.out / "data_size.md").write_text("\n".join(table) + "\n")
    (args.out / "data_size.json").write_text(
        json.dumps(
            {
                "sizes": pts,
                "train_seeds": seeds,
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

    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    ns = [p["n"] for p in pts]
    for key, fmt in (("corrector", "o-"), ("calibrated+corrector", "s-")):
        ax.errorbar(
            ns,
            [1e3 * p[key][0] for p in pts],
            yerr=[1e3 * p[key][1] for p in pts],
            fmt=fmt,
            capsize=3,
            label=("PID + corrector" if key == "corrector" else "calibrated PID + corrector")
            + f" (mean ± std, {len(seeds)} seeds)",
        )
    ax.plot(ns, [1e3 * p["calibrated"] for p in pts], "^:", color="g", label="PID calibrated on these rows")
    ax.set_xscale("log", base=2)
    ax.axhline(1e3 * pid, color="k", ls="--", label="PID")
    ax.set_xlabel("trajectories in the database")
    ax.set_ylabel("held-out mean tip error (mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "data_size.png", dpi=100)
    print("\n".join(table))


if __name__ == "__main__":
    main()
