"""FWA-BPNN-PID tunings on the realistic plant: the paper circle on several robots and the default database's paths.

    python scripts/fwa_realistic_eval.py [--tunings ideal realistic] [--pid] [--seeds 0 1 2 3 4] [--db-seed 0]
        [--duration 100] [--tuned NAME=FILE.json ...] [--per-robot DIR] [--json OUT.json]

One batched closed loop (:func:`snake_rl.controllers.closed_loop`, one robot per row,
:class:`snake_rl.controllers.plant.Plant` with the realistic defaults ``PlantConfig()``). For every
method (each shipped tuning in ``--tunings``, each ``--tuned`` file, and with ``--pid`` the
joint-space PID the data-driven database uses) it runs

* the paper circle on the realistic robot of every seed in ``--seeds`` (the issue's 5-20 mm band);
* the default database's eight varied trajectories (``snake_rl.trajectories.sets`` with its
  default config, draw seed 0, ``--duration`` s: the rows of ``python -m snake_rl.data.build
  n_trajectories=8``; its ninth row is the circle, the seed ``--db-seed`` circle row above) on the
  robot of ``--db-seed``.

``--per-robot DIR`` adds the method ``per-robot``: on each seed's circle the tuning ``DIR/seed<S>.json``
(tuned on that robot). Errors are of the true tip against the desired path, sampled every
``--sample-dt`` (the database's 1 s); a row "fails" as the database build would drop it (tip error
above 0.1 m, ``failures.max_tip_error``). Prints Markdown tables (docs/plant.md).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import torch

from snake_rl.controllers import PID, ControllerStack, TunedBPNN, closed_loop, default_fwa_bpnn_pid
from snake_rl.controllers.plant import Plant, PlantConfig
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.trajectories import paper_circle
from snake_rl.trajectories.sets import make_trajectory_set

MAX_TIP_ERROR = 0.1  # m: the database build's failures.max_tip_error


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tunings", nargs="*", default=["ideal", "realistic"], help="shipped FWA-BPNN-PID tunings")
    p.add_argument("--tuned", nargs="*", default=[], help="NAME=FILE.json: more FWA-BPNN-PID tunings (TunedBPNN files)")
    p.add_argument("--per-robot", default=None, help="directory of seed<S>.json tunings, one per robot (circle rows)")
    p.add_argument("--pid", action="store_true", help="also the joint-space PID (the database's default controller)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="plant seeds of the circle rows")
    p.add_argument("--db-seed", type=int, default=0, help="the robot of the database rows (plant_seed)")
    p.add_argument("--db-rows", type=int, default=8, help="varied database trajectories (0: none)")
    p.add_argument("--duration", type=float, default=100.0)
    p.add_argument("--sample-dt", type=float, default=1.0)
    p.add_argument("--control-dt", type=float, default=0.01)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    nominal = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1)
    dyn = SnakeDynamics(nominal)
    real = PlantConfig()
    dt = args.control_dt

    methods = []  # (name, controller factory for n rows, rows: [(label, trajectory, plant seed)])
    db_trajs, db_names = [], []
    if args.db_rows:
        trs, names, _ = make_trajectory_set(args.db_rows, nominal.reach, args.duration, seed=0)
        db_trajs, db_names = trs[1:], names[1:]  # row 0 is the paper circle
    circle_rows = [(f"circle, seed {s}", paper_circle(), s) for s in args.seeds]
    db_rows = [(f"db {i + 1} {n}", tr, args.db_seed) for i, (tr, n) in enumerate(zip(db_trajs, db_names))]
    rows_all = circle_rows + db_rows
    for name in args.tunings:
        tuned = default_fwa_bpnn_pid(dyn, dt=dt, tuning=name)[1]
        methods.append((f"FWA-BPNN-PID, tuning={name}", [tuned] * len(rows_all), rows_all))
    for spec in args.tuned:
        name, _, path = spec.partition("=")
        if not path:
            raise SystemExit(f"--tuned expects NAME=FILE.json, got {spec!r}")
        methods.append((f"FWA-BPNN-PID, {name}", [TunedBPNN.load(path)] * len(rows_all), rows_all))
    if args.per_robot:
        per = [TunedBPNN.load(Path(args.per_robot) / f"seed{s}.json") for s in args.seeds]
        methods.append(("FWA-BPNN-PID, tuned per robot", per, circle_rows))
    if args.pid:
        methods.append(("PID (joint space)", ["pid"] * len(rows_all), rows_all))

    controllers, sizes, trajs, seeds, index = [], [], [], [], []
    last = None
    for mname, ctrls, rows in methods:
        for c, (label, tr, s) in zip(ctrls, rows):
            if c is last:  # consecutive rows with the same parameters share one batched controller
                sizes[-1] += 1
            elif c == "pid":
                controllers.append(PID(dyn.n_dof, dt=dt, model=dyn))
                sizes.append(1)
            else:
                controllers.append(c.controller(dyn.n_dof, model=dyn, dt=dt))
                sizes.append(1)
            last = c
            trajs.append(tr)
            seeds.append(s)
            index.append((mname, label))
        last = None
    plant = Plant([real] * len(trajs), nominal, seeds)
    t0, c0 = time.perf_counter(), time.process_time()
    td = closed_loop(
        dyn,
        ControllerStack(controllers, sizes),
        trajs,
        args.duration,
        control_dt=dt,
        sample_dt=args.sample_dt,
        plant=plant,
        generator=torch.Generator().manual_seed(0),
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    err = (td["x_tip"] - td["x_des"]).norm(dim=-1)  # (B, T) m
    t = td["t"][0]
    results = {}
    for i, (mname, label) in enumerate(index):
        e = err[i]
        over = (e > MAX_TIP_ERROR).nonzero()
        results.setdefault(mname, {})[label] = {
            "mean_mm": float(e.mean()) * 1e3,
            "max_mm": float(e.max()) * 1e3,
            "failed": bool(len(over)),
            "first_over_s": float(t[over[0, 0]]) if len(over) else None,
        }
    load = open("/proc/loadavg").read().split()[:3]
    print(
        f"{len(trajs)} rows, {args.duration:g} s, {wall:.0f} s wall, {cpu:.0f} s CPU, load {' '.join(load)}, "
        f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB\n"
    )
    for mname, res in results.items():
        circ = torch.tensor([res[r[0]]["mean_mm"] for r in circle_rows if r[0] in res])
        if len(circ):
            in_band = [5.0 <= float(x) <= 20.0 for x in circ]
            print(
                f"{mname}: paper circle over seeds {args.seeds}: mean {float(circ.mean()):.2f} mm "
                f"(std {float(circ.std()) if len(circ) > 1 else 0.0:.2f}, min {float(circ.min()):.2f}, "
                f"max {float(circ.max()):.2f}); in 5-20 mm on {sum(in_band)} of {len(circ)} robots"
            )
        db = [res[r[0]] for r in db_rows if r[0] in res]
        if db:
            print(
                f"{mname}: database rows on seed {args.db_seed}: {sum(d['failed'] for d in db)} of {len(db)} "
                f"over {MAX_TIP_ERROR * 1e3:g} mm; mean of row means {sum(d['mean_mm'] for d in db) / len(db):.2f} mm"
            )
    print()
    names = list(results)
    print("| row | " + " | ".join(f"{m}: mean / max (mm)" for m in names) + " |")
    print("| --- |" + " ---: |" * len(names))
    for label, _, _ in rows_all:
        cells = []
        for m in names:
            r = results[m].get(label)
            if r is None:
                cells.append("-")
                continue
            flag = f" (> 0.1 m from {r['first_over_s']:g} s)" if r["failed"] else ""
            cells.append(f"{r['mean_mm']:.2f} / {r['max_mm']:.2f}{flag}")
        print(f"| {label} | " + " | ".join(cells) + " |")
    if args.json:
        out = {"args": vars(args), "wall_s": wall, "cpu_s": cpu, "load": load, "results": results}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
