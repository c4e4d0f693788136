"""The data-driven comparison, one batched closed loop per robot: correctors beside PID and calibrated PID.

    python scripts/data_driven_closed_loop.py RUN_DIR [RUN_DIR ...] [--robots 0 1] [--trajectories FILE.yaml]
        [--seeds 1] [--out FILE.md]

Every RUN_DIR is a data-driven run on the SAME database. For each robot seed of ``--robots`` (the
database's kind of plant drawn with that seed; the database's own seed is the "same robot", any
other a transfer), ONE closed loop runs on every trajectory: ``pid``, ``calibrated`` (least squares
on the database's train rows, :mod:`snake_rl.controllers.calibration`) and, per run, ``corrector[<run>]``
and ``calibrated+corrector[<run>]`` (:mod:`snake_rl.tasks.dataset_tracking`). Prints one Markdown
table per robot (pooled over the trajectories) with every method's mean tip error over the PID's and
over the calibrated PID's, and writes the per-trajectory tables and the JSON beside ``--out``.
``--ilc N``: also iterative learning control (:mod:`snake_rl.controllers.ilc`) with N trials after the
first on each evaluated path itself, the repeated-trajectory upper bound that does not generalise.
``--calibrate-each``: also ``calibrated[<run>]`` for every run whose train rows differ from the first
run's (least squares on that run's rows only; the data-size script's classical curve).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch


def main(argv=None) -> None:
    from snake_rl.cli.runs import load_run
    from snake_rl.controllers.calibration import calibrate
    from snake_rl.controllers.ilc import ILCConfig
    from snake_rl.data.build import make_arm
    from snake_rl.evaluation.tracking import (
        calibrated_setpoint,
        compare_methods,
        controller_factory,
        corrector_setpoint,
        load_trajectory_file,
        methods_table,
        robot_factory,
        run_ilc,
    )
    from snake_rl.tasks.database import database, rows
    from snake_rl.tasks.dataset_tracking import corrector_spec
    from snake_rl.tasks.spec import DEFAULT_TRAJECTORIES, QUERY_DT

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--robots", type=int, nargs="+", default=None, help="plant seeds (default: the database's)")
    p.add_argument("--trajectories", type=Path, default=DEFAULT_TRAJECTORIES)
    p.add_argument("--seeds", type=int, default=1, help="tracker-noise draws per trajectory")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--sample-dt", type=float, default=QUERY_DT, help="set-point query and error sample period (s)")
    p.add_argument("--out", type=Path, default=Path("data_driven_closed_loop.md"))
    p.add_argument("--ilc", type=int, default=0, help="ILC trials after the first on each trajectory (0: no ILC)")
    p.add_argument("--ilc-gain", type=float, default=0.8)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--calibrate-each", action="store_true", help="also calibrated[<run>] from each run's own train rows"
    )
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    runs = [load_run(r) for r in args.runs]
    db = database(runs[0].cfg.env)
    for r, path in zip(runs[1:], args.runs[1:]):
        if database(r.cfg.env) is not db:
            raise SystemExit(f"{path}: another database than {args.runs[0]}'s")
    build = db.meta["config"]
    dyn = make_arm(build)
    train, _ = rows(runs[0].cfg.env, db.n_trajectories)

    def calibrated_on(train_rows):
        """Least squares on the (q, x_meas) samples of the database rows ``train_rows``."""
        sr = db.samples[torch.tensor(list(train_rows))]
        return calibrate(dyn, sr.get("q"), sr.get("x_meas"))

    t0 = time.process_time()
    model = calibrated_on(train)
    cal_s = time.process_time() - t0
    entries = load_trajectory_file(args.trajectories)
    names = [n for n, _, _ in entries for _ in range(args.seeds)]
    trs = [t for _, t, _ in entries for _ in range(args.seeds)]
    durs = [d for _, _, d in entries for _ in range(args.seeds)]
    duration = float(args.duration or max(durs))
    sample_dt = float(build["sample_dt"])
    cal = calibrated_setpoint(model)
    methods = {"pid": None, "calibrated": cal}

    make_ctrl = controller_factory(build)
    if args.calibrate_each:
        seen = {tuple(train)}
        for path, r in zip(args.runs, runs):
            rows_r = tuple(rows(r.cfg.env, db.n_trajectories)[0])
            if rows_r not in seen:
                seen.add(rows_r)
                methods[f"calibrated[{path.name}]"] = calibrated_setpoint(calibrated_on(rows_r))

    for path, r in zip(args.runs, runs):
        spec = corrector_spec(r.cfg.env)
        methods[f"corrector[{path.name}]"] = corrector_setpoint(
            r.actor, spec, trs, duration, sample_dt, r.env.action_low, r.env.action_high
        )
        methods[f"calibrated+corrector[{path.name}]"] = corrector_setpoint(
            r.actor, spec, trs, duration, sample_dt, r.env.action_low, r.env.action_high, base=cal
        )
    out_json, text = (
        {},
        [
            f"calibration: residual {1e3 * model.rms_before:.3f} -> {1e3 * model.rms_after:.3f} mm RMS per axis "
            f"({cal_s:.0f} s CPU)\n"
        ],
    )
    for seed in args.robots or [int(build.get("plant_seed", 0))]:
        wall, cpu = time.perf_counter(), time.process_time()
        res = compare_methods(
            methods,
            dyn,
            robot_factory(build, seed),
            make_ctrl,
            trs,
            duration,
            build["control_dt"],
            args.sample_dt,
            names=names,
            durations=durs,
            generator=torch.Generator().manual_seed(0),
        )
        res["timing"] = {
            "wall_s": time.perf_counter() - wall,
            "cpu_s": time.process_time() - cpu,
            "rows": len(methods) * len(trs),
        }
        out_json[str(seed)] = res
        pid, calm = res["methods"]["pid"]["mean_error"], res["methods"]["calibrated"]["mean_error"]
        text.append(
            f"### robot plant_seed={seed} ({'the database robot' if seed == int(build.get('plant_seed', 0)) else 'transfer'}), "
            f"{len(entries)} trajectories x {args.seeds} noise draw(s), {duration:g} s; "
            f"{res['timing']['wall_s']:.0f} s wall, {res['timing']['cpu_s']:.0f} s CPU for {res['timing']['rows']} rows\n"
        )
        text.append("| method | mean (mm) | RMS (mm) | max (mm) | effort (N m) | mean / pid | mean / calibrated |")
        text.append("|---|---:|---:|---:|---:|---:|---:|")
        for m, st in res["methods"].items():
            text.append(
                f"| {m} | {1e3 * st['mean_error']:.3f} | {1e3 * st['rms_error']:.3f} | {1e3 * st['max_error']:.3f} | "
                f"{st['effort']:.3f} | {st['mean_error'] / pid:.3f} | {st['mean_error'] / calm:.3f} |"
            )
        text.append("\nPer trajectory:\n\n" + methods_table(res) + "\n")
        print("\n".join(text[-3 - len(res["methods"]) :]), flush=True)
        if args.ilc:  # the repeated-trajectory upper bound: ILC practises on each evaluated path
            wall = time.perf_counter()
            trials = run_ilc(
                dyn,
                robot_factory(build, seed),
                make_ctrl,
                [t for _, t, _ in entries],
                duration,
                build["control_dt"],
                args.sample_dt,
                ILCConfig(gain=args.ilc_gain, iterations=args.ilc),
                generator=torch.Generator().manual_seed(0),
            )
            res["ilc"] = trials
            text.append(
                f"ILC (gain {args.ilc_gain}, lead 1 sample), pooled over the trajectories, "
                f"{time.perf_counter() - wall:.0f} s wall:\n"
            )
            text.append("| trial | mean (mm) | RMS (mm) | max (mm) | effort (N m) | mean / pid (trial 0) |")
            text.append("|---|---:|---:|---:|---:|---:|")
            for j, st in enumerate(trials):
                text.append(
                    f"| {j} | {1e3 * st['mean_error']:.3f} | {1e3 * st['rms_error']:.3f} | {1e3 * st['max_error']:.3f} | "
                    f"{st['effort']:.3f} | {st['mean_error'] / trials[0]['mean_error']:.3f} |"
                )
            text.append("")
            print("\n".join(text[-len(trials) - 4 :]), flush=True)
    out_json["calibration"] = model.to_dict()
    args.out.write_text("\n".join(text) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps(out_json, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
