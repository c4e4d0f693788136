"""Benchmark of the database build's closed loop: one batch of B rows against B = 1, same run.

    python scripts/data_bench_build.py [--rows 101] [--seconds 1.0] [--controller pid] [--links 10]

Simulates ``--seconds`` of the build's closed loop (the default trajectory set, control_dt 0.01 s)
once with 1 row and once with ``--rows`` rows, on one torch thread, and prints the CPU time per
control step of each and their ratio: the cost of simulating all rows in one batch relative to a
single row (a full build is ``duration / control_dt`` such steps plus the controller's tuning).
CPU (process) time is used because the machine is shared; wall times are printed too.
"""

from __future__ import annotations

import argparse
import time

import torch


def run(rows: int, seconds: float, controller: str, links: int) -> tuple[float, float]:
    from snake_rl.controllers import closed_loop
    from snake_rl.data.build import default_config, make_arm, make_controller
    from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

    cfg = default_config(["out=unused", f"arm.n_links={links}", f"arm.link_length={1.0 / links}"])
    dyn = make_arm(cfg)
    trajs, _, _ = make_trajectory_set(
        rows - 1, dyn.params.reach, cfg["duration"], 0, TrajectorySetConfig.from_dict(cfg["trajectories"])
    )
    ctrl, _ = make_controller(controller, dyn, cfg["control_dt"], {})
    steps = round(seconds / cfg["control_dt"])
    cpu, wall = time.process_time(), time.perf_counter()
    closed_loop(dyn, ctrl, trajs, duration=seconds, control_dt=cfg["control_dt"], sample_dt=seconds, reach_margin=None)
    return (time.process_time() - cpu) / steps, (time.perf_counter() - wall) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=101)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--controller", default="pid", choices=("pid", "computed_torque"))
    ap.add_argument("--links", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(1)
    one = run(1, args.seconds, args.controller, args.links)
    many = run(args.rows, args.seconds, args.controller, args.links)
    print(f"{args.links}-link arm, {args.controller}, {args.seconds} s simulated")
    print(f"B = 1:    {one[0] * 1e3:.1f} ms CPU per control step ({one[1] * 1e3:.1f} ms wall)")
    print(f"B = {args.rows}:  {many[0] * 1e3:.1f} ms CPU per control step ({many[1] * 1e3:.1f} ms wall)")
    print(
        f"ratio B={args.rows} / B=1: {many[0] / one[0]:.2f} (CPU), i.e. {args.rows * one[0] / many[0]:.1f}x the "
        "throughput of one-row runs"
    )


if __name__ == "__main__":
    main()
