"""Error budget of the realistic plant: FWA-BPNN-PID's tip error on the paper circle, effect by effect.

    python scripts/plant_error_budget.py [--duration 100] [--seeds 0 1 2 3 4] [--budget-seed 0] [--tuning ideal]

One batched closed loop (one robot per row, :class:`snake_rl.controllers.plant.Plant`): the
realistic plant for every seed in ``--seeds`` (mean and spread over robots), then for the robot
``--budget-seed`` the ideal plant, every effect switched off alone ("all but X") and every effect
alone ("only X"). The controller is the shipped FWA-BPNN-PID (``--tuning``: one of the shipped
tunings, default ``ideal``) on the nominal 10-link arm; errors
are of the true tip against the desired path, sampled every ``--sample-dt`` seconds (the
database's 1 s), and of the tracker's ``x_meas``. Prints a Markdown table (docs/plant.md).
"""

from __future__ import annotations

import argparse
import time

import torch

from snake_rl.controllers import closed_loop, default_fwa_bpnn_pid
from snake_rl.controllers.plant import EFFECTS, Plant, PlantConfig, only, without
from snake_rl.controllers.tuning import DEFAULT_TUNING, TUNINGS
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.trajectories import paper_circle


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=100.0, help="seconds (the paper circle: one 100 s revolution)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="plant seeds of the realistic rows")
    p.add_argument("--budget-seed", type=int, default=0, help="the robot of the per-effect rows")
    p.add_argument("--sample-dt", type=float, default=1.0)
    p.add_argument("--control-dt", type=float, default=0.01)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--tuning", choices=sorted(TUNINGS), default=DEFAULT_TUNING, help="the shipped FWA-BPNN-PID tuning")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    nominal = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1)
    dyn = SnakeDynamics(nominal)
    real = PlantConfig()
    rows = [(f"realistic, seed {s}", real, s) for s in args.seeds]
    rows.append(("ideal", PlantConfig.ideal(), args.budget_seed))
    rows += [(f"all but {e}", without(real, e), args.budget_seed) for e in EFFECTS]
    rows += [(f"only {e}", only(real, e), args.budget_seed) for e in EFFECTS]
    plant = Plant([r[1] for r in rows], nominal, [r[2] for r in rows])
    controller, _ = default_fwa_bpnn_pid(dyn, dt=args.control_dt, tuning=args.tuning)
    t0 = time.perf_counter()
    td = closed_loop(
        dyn,
        controller,
        paper_circle(),
        args.duration,
        control_dt=args.control_dt,
        sample_dt=args.sample_dt,
        batch_size=len(rows),
        plant=plant,
        generator=torch.Generator().manual_seed(0),
    )
    wall = time.perf_counter() - t0
    true_err = (td["x_tip"] - td["x_des"]).norm(dim=-1) * 1e3  # mm
    meas_err = (td["x_meas"] - td["x_des"]).norm(dim=-1) * 1e3
    n = len(args.seeds)
    seeds_mean = true_err[:n].mean(-1)
    print(f"paper circle, {args.duration:g} s, FWA-BPNN-PID, {len(rows)} robots in one batch, {wall:.0f} s wall\n")
    print(
        f"realistic plant over seeds {args.seeds}: mean tip error {float(seeds_mean.mean()):.2f} mm "
        f"(std {float(seeds_mean.std()) if n > 1 else 0.0:.2f}, min {float(seeds_mean.min()):.2f}, "
        f"max {float(seeds_mean.max()):.2f})\n"
    )
    print("| plant | mean tip error (mm) | max (mm) | mean x_meas error (mm) |")
    print("| --- | ---: | ---: | ---: |")
    for i, (name, _, _) in enumerate(rows):
        print(
            f"| {name} | {float(true_err[i].mean()):.3f} | {float(true_err[i].max()):.3f} | "
            f"{float(meas_err[i].mean()):.3f} |"
        )


if __name__ == "__main__":
    main()
