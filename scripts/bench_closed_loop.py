#!/usr/bin/env python
"""Closed-loop row-periods per second: the compiled kernel against the torch path and MuJoCo's bare physics.

The closed loop is the data-driven half's: the realistic 10-link robot (``PlantConfig()``, robot
0, every effect on), the joint-space PID on the nominal model, the IK reference tracker, stepped
every 0.01 s (``snake_rl.controllers.closed_loop``, set-point = desired path, a sample every
0.1 s), tracking the paper circle and random splines (one trajectory per row). Columns, in
row-periods per second (rows x control periods / s, one thread, best of ``--repeats``
interleaved tries):

* ``compiled``: ``closed_loop(..., backend="compiled")`` (Numba; compiled once before timing);
* ``torch``: ``closed_loop(..., backend="torch")`` (fewer periods, ``--torch-seconds``);
* ``mujoco``: ``mujoco.rollout`` of the same nominal arm (``snake_rl.dynamics.mjcf``: RK4 at 0.01 s,
  zero torque, no controller), the bare physics;
* the ratios ``compiled / torch`` and ``compiled / mujoco``, taken in the same run.

Example::

    python scripts/bench_closed_loop.py                    # rows 1, 8, 64, 256
    python scripts/bench_closed_loop.py --rows 64 --seconds 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from snake_rl.controllers import PID, closed_loop
from snake_rl.controllers.plant import Plant, PlantConfig
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

ARM = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1)
CONTROL_DT = 0.01


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, nargs="+", default=[1, 8, 64, 256], help="batch rows (trajectories)")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds of the compiled and MuJoCo runs")
    p.add_argument("--torch-seconds", type=float, default=0.5, help="simulated seconds of the torch path's run")
    p.add_argument("--repeats", type=int, default=3, help="interleaved tries; the best counts")
    p.add_argument("--no-torch", action="store_true", help="skip the torch path")
    return p.parse_args(argv)


def loop_fn(rows: int, seconds: float, backend: str):
    dyn = SnakeDynamics(ARM)
    trajs, _, _ = make_trajectory_set(rows - 1, ARM.reach, max(seconds, 1.0), 0, TrajectorySetConfig.from_dict(None))

    def run():
        plant = Plant(PlantConfig(), ARM, 0)
        closed_loop(
            dyn, PID(ARM.n_dof, model=dyn), trajs, seconds, control_dt=CONTROL_DT, sample_dt=0.1, plant=plant,
            backend=backend, generator=torch.Generator().manual_seed(0),
        )  # fmt: skip

    return run, rows * int(round(seconds / CONTROL_DT))


def mujoco_fn(rows: int, seconds: float):
    import mujoco
    from mujoco import rollout

    from snake_rl.dynamics.mjcf import mujoco_model

    steps = int(round(seconds / CONTROL_DT))
    model = mujoco_model(ARM, dt=CONTROL_DT, integrator="RK4")
    datas = [mujoco.MjData(model)]
    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    rng = np.random.default_rng(0)
    init = np.zeros((rows, nstate))
    init[:, 1 : 1 + model.nq] = rng.uniform(-0.5, 0.5, (rows, model.nq))
    control = np.zeros((rows, steps, model.nu))
    state = np.zeros((rows, steps, nstate))
    sensordata = np.zeros((rows, steps, 0))

    def run():
        rollout.rollout(model, datas, init, control, nstep=steps, state=state, sensordata=sensordata)

    return run, rows * steps


def best(fn, repeats: int) -> float:
    """The shortest of ``repeats`` timed calls of ``fn`` (seconds)."""
    out = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t)
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    warm, _ = loop_fn(2, 0.2, "compiled")
    warm()  # compile (or load the cache) before timing
    print(f"realistic robot 0, PID, IK tracker, {CONTROL_DT} s periods; one thread; best of {args.repeats}")
    print("| rows | compiled | torch | mujoco (bare physics) | compiled / torch | compiled / mujoco |")
    print("|---:|---:|---:|---:|---:|---:|")
    for rows in args.rows:
        fns = {"compiled": loop_fn(rows, args.seconds, "compiled"), "mujoco": mujoco_fn(rows, args.seconds)}
        if not args.no_torch:
            fns["torch"] = loop_fn(rows, args.torch_seconds, "torch")
        seconds = {k: float("inf") for k in fns}
        for _ in range(args.repeats):  # interleaved, so load changes hit every column alike
            for k, (fn, _work) in fns.items():
                seconds[k] = min(seconds[k], best(fn, 1))
        rate = {k: fns[k][1] / seconds[k] for k in fns}
        c, m, tr = rate["compiled"], rate["mujoco"], rate.get("torch")
        torch_cols = ("-", "-") if tr is None else (f"{tr:,.0f}", f"{c / tr:.1f}")
        print(f"| {rows} | {c:,.0f} | {torch_cols[0]} | {m:,.0f} | {torch_cols[1]} | {c / m:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
