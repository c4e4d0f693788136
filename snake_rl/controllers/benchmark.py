"""Command line: tune the FWA-BPNN-PID and measure the classical controllers on a trajectory.

    python -m snake_rl.controllers.benchmark tune [--out FILE.json] [--write-default] [--max-evals 60]
    python -m snake_rl.controllers.benchmark evaluate [--duration 100] [--controllers pid,fwa_bpnn_pid,...]
    python -m snake_rl.controllers.benchmark fwa          # FWA variants on sphere / Rastrigin (10-D)
    python -m snake_rl.controllers.benchmark stability    # mass-matrix spread, discrete stability of the PIDs

``evaluate`` runs each controller on the 10 x 0.1 m x 0.1 kg arm (RK4, control_dt 0.01 s) along the
paper circle (default) and prints, per controller, the tip tracking errors at the 1 s samples (the
paper's sampling): mean Euclidean error (m), MSE (mean over samples and coordinates of the squared
coordinate error, m^2), RMSE and max (m). ``ct_wrong`` / ``*_wrong`` use a controller model with
masses and lengths 20 % too large; ``--sensor-noise`` and ``--tau-dist`` add the paper's kinds of
perturbation. The table goes to stdout and, with ``--json``, to a file.
"""

from __future__ import annotations

import argparse
import itertools
import json
import pprint
import sys
import time
from pathlib import Path

import torch

from snake_rl.controllers.base import ControllerStack
from snake_rl.controllers.bpnn_pid import BPNNPID, BPNNConfig
from snake_rl.controllers.computed_torque import ComputedTorque, wrong_model
from snake_rl.controllers.fwa import fwa_minimize, rastrigin, sphere
from snake_rl.controllers.pid import PID
from snake_rl.controllers.simulate import closed_loop, tracking_errors
from snake_rl.controllers.tuning import TunedBPNN, default_fwa_bpnn_pid, tune_bpnn_pid
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.kinematics import solve_ik
from snake_rl.trajectories import Circle, make_trajectory

#: The data-driven part's arm (the paper gives no numbers; project defaults).
ARM10 = dict(n_links=10, link_length=0.1, link_mass=0.1)
CONTROLLERS = ("pid", "pid_wrong", "bpnn_pid", "fwa_bpnn_pid", "fwa_bpnn_pid_wrong", "ct", "ct_wrong")
WRONG_FACTOR = 1.2
DEFAULT_MODULE = Path(__file__).with_name("tuned_default.py")


def build(name: str, dyn: SnakeDynamics, dt: float, tuned_path=None):
    wrong = name.endswith("_wrong")
    model = wrong_model(dyn.params, WRONG_FACTOR) if wrong else dyn
    base = name[:-6] if wrong else name
    if base == "pid":
        return PID(dyn.n_dof, dt=dt, model=model)
    if base == "bpnn_pid":
        return BPNNPID(dyn.n_dof, dt=dt, model=model)
    if base == "fwa_bpnn_pid":
        if tuned_path:
            return TunedBPNN.load(tuned_path).controller(dyn.n_dof, model=model, dt=dt)
        return default_fwa_bpnn_pid(dyn, model=model, dt=dt)[0]
    if base == "ct":
        return ComputedTorque(model, dt=dt)
    raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")


def _evaluate(args) -> int:
    torch.set_num_threads(args.threads)
    dyn = SnakeDynamics(SnakeParams(**ARM10, kinematics=args.kinematics), integrator=args.integrator)
    traj = make_trajectory(args.trajectory)
    names = args.controllers.split(",")
    stack = ControllerStack([build(name, dyn, args.control_dt, args.tuned) for name in names])
    t0 = time.perf_counter()
    dist = torch.full((dyn.n_dof,), args.tau_dist, dtype=torch.float64) if args.tau_dist else None
    td = closed_loop(
        dyn,
        stack,
        traj,
        args.duration,
        control_dt=args.control_dt,
        sample_dt=args.sample_dt,
        sensor_noise=args.sensor_noise,
        generator=torch.Generator().manual_seed(args.seed),
        tau_dist=dist,
        progress=args.progress,
        batch_size=len(names),
    )
    wall = time.perf_counter() - t0
    meas = "x_meas" if args.sensor_noise else "x_tip"
    errs = tracking_errors(td, measured=meas)
    rows = {}
    print(f"{len(names)} controllers in one batch, {args.duration} s simulated ({args.integrator}) in {wall:.0f} s")
    for i, name in enumerate(names):
        rows[name] = err = {k: float(v[i]) for k, v in errs.items()}
        print(
            f"{name:>20s}  mean {err['mean']:.4e} m  mse {err['mse']:.4e} m^2  rmse {err['rmse']:.4e} m  "
            f"max {err['max']:.4e} m",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "errors": rows}, indent=1))
    return 0


def _tune(args) -> int:
    torch.set_num_threads(args.threads)
    dyn = SnakeDynamics(SnakeParams(**ARM10))
    t0 = time.perf_counter()
    tuned = tune_bpnn_pid(
        dyn,
        trajectory=make_trajectory(args.trajectory),
        duration=args.duration,
        max_evals=args.max_evals,
        seed=args.seed,
        progress=True,
    )
    tuned.meta["command"] = "python -m snake_rl.controllers.benchmark " + " ".join(sys.argv[1:])
    tuned.meta["wall_s"] = round(time.perf_counter() - t0, 1)
    print(
        f"ITAE {tuned.baseline_fitness:.6g} (default) -> {tuned.fitness:.6g} (tuned), lr {tuned.lr:.4g}, "
        f"momentum {tuned.momentum:.4g}, {tuned.n_evals} evaluations, {tuned.meta['wall_s']} s"
    )
    if args.out:
        print("saved", tuned.save(args.out))
    if args.write_default:
        DEFAULT_MODULE.write_text(
            '"""FWA-BPNN-PID parameters shipped with the package (loaded by ``default_fwa_bpnn_pid``).\n\n'
            f'Generated by ``{tuned.meta["command"]}``; do not edit by hand.\n"""\n\n'
            f"TUNED = {pprint.pformat(tuned.to_dict(), width=110, sort_dicts=True)}\n"
        )
        print("wrote", DEFAULT_MODULE)
    return 0


def _fwa(args) -> int:
    """EFWA / FWA on the 10-D sphere and Rastrigin, shifted and not, against uniform random search."""
    d = 10
    problems = [("sphere", 0.0, 100.0), ("sphere", 1.7, 100.0), ("rastrigin", 0.0, 5.12), ("rastrigin", 1.3, 5.12)]
    for fname, shift, half in problems:
        fn = (lambda x, s=shift: sphere(x, s)) if fname == "sphere" else (lambda x, s=shift: rastrigin(x, s))
        cells = []
        for variant in ("efwa", "fwa", "dynfwa", "random"):
            vals = []
            for seed in range(args.seeds):
                if variant == "random":
                    g = torch.Generator().manual_seed(seed)
                    vals.append(
                        float(
                            fn(torch.rand(args.max_evals, d, generator=g, dtype=torch.float64) * 2 * half - half).min()
                        )
                    )
                else:
                    vals.append(
                        fwa_minimize(
                            fn, [-half] * d, [half] * d, max_evals=args.max_evals, seed=seed, variant=variant
                        ).f
                    )
            cells.append(f"{variant} {min(vals):.3g}..{max(vals):.3g}")
        print(f"{fname:>9s} shift {shift:<4}  " + "  ".join(cells))
    return 0


def _stability(args) -> int:
    """Mass-matrix spread of the 10-link arm and discrete (ZOH) stability of the PID designs."""
    dt = args.control_dt
    dyn = SnakeDynamics(SnakeParams(**ARM10))
    q = solve_ik(dyn, Circle().positions(torch.zeros(1, dtype=torch.float64))).q[0]
    H = dyn.mass_matrix(q)
    ev = torch.linalg.eigvalsh(H)
    print(f"H eigenvalues at the circle's start posture: {float(ev.min()):.4g} .. {float(ev.max()):.4g} kg m^2")
    n = H.shape[0]
    Hi = torch.linalg.inv(H)
    eye, zero = torch.eye(n, dtype=H.dtype), torch.zeros(n, n, dtype=H.dtype)
    phi = torch.cat([torch.cat([eye, dt * eye], 1), torch.cat([zero, eye], 1)], 0)
    gam = torch.cat([0.5 * dt * dt * Hi, dt * Hi], 0)

    def rho_pd(kp, kd):  # torque-unit decoupled PD, ZOH, linearised at q (gravity compensated)
        K = torch.cat([kp * eye, kd * eye], 1)
        return float(torch.linalg.eigvals(phi - gam @ K).abs().max())

    for kp, kd in ((10.0, 0.1), (10.0, 0.2), (10.0, 0.3), (1.0, 0.3)):
        print(f"torque-unit PD kp={kp} N m/rad kd={kd} N m s/rad: spectral radius {rho_pd(kp, kd):.6f}")

    def rho_bpnn(kp, ki, kd, g):  # incremental PID on e'' = g v with ZOH
        cv = torch.tensor([-kp - ki * dt - kd / dt, 0.0, 1.0, kp + 2 * kd / dt, -kd / dt], dtype=torch.float64)
        A = torch.zeros(5, 5, dtype=torch.float64)
        A[0] = torch.tensor([1.0, dt, 0, 0, 0], dtype=torch.float64) + 0.5 * dt * dt * g * cv
        A[1] = torch.tensor([0.0, 1.0, 0, 0, 0], dtype=torch.float64) + dt * g * cv
        A[2], A[3, 0], A[4, 3] = cv, 1.0, 1.0
        return float(torch.linalg.eigvals(A).abs().max())

    c = BPNNConfig()
    for box in (
        ((c.kp_min, c.kp_max), (c.ki_min, c.ki_max), (c.kd_min, c.kd_max)),
        ((0.0, 200.0), (0.0, 1000.0), (0.0, 40.0)),
    ):
        grid = [torch.linspace(lo, hi, 7).tolist() for lo, hi in box]
        worst = max(rho_bpnn(kp, ki, kd, g) for kp, ki, kd in itertools.product(*grid) for g in (0.5, 1.0, 1.73, 2.0))
        print(f"BPNN-PID gain box {box}: worst spectral radius over g in [0.5, 2]: {worst:.6f}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m snake_rl.controllers.benchmark", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("evaluate", help="tracking errors of controllers on a trajectory")
    e.add_argument("--controllers", default="pid,fwa_bpnn_pid,ct,ct_wrong")
    e.add_argument("--trajectory", default="circle")
    e.add_argument("--duration", type=float, default=100.0)
    e.add_argument("--control-dt", type=float, default=0.01)
    e.add_argument("--sample-dt", type=float, default=1.0)
    e.add_argument("--sensor-noise", type=float, default=0.0)
    e.add_argument("--tau-dist", type=float, default=0.0, help="constant torque disturbance on every coordinate (N m)")
    e.add_argument("--kinematics", default="rigid")
    e.add_argument("--integrator", default="rk4", help="the plant's integrator: rk4 or semi_implicit_euler")
    e.add_argument("--tuned", default=None, help="a TunedBPNN JSON file (default: the shipped parameters)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--threads", type=int, default=1)
    e.add_argument("--progress", action="store_true")
    e.add_argument("--json", default=None)
    t = sub.add_parser("tune", help="tune the FWA-BPNN-PID on the 10-link arm")
    t.add_argument("--trajectory", default="circle")
    t.add_argument("--duration", type=float, default=2.0)
    t.add_argument("--max-evals", type=int, default=60)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--out", default=None)
    t.add_argument("--write-default", action="store_true", help=f"rewrite {DEFAULT_MODULE.name}")
    f = sub.add_parser("fwa", help="FWA variants on benchmark functions")
    f.add_argument("--max-evals", type=int, default=20_000)
    f.add_argument("--seeds", type=int, default=5)
    s = sub.add_parser("stability", help="mass-matrix spread and discrete stability of the PID designs")
    s.add_argument("--control-dt", type=float, default=0.01)
    args = p.parse_args(argv)
    return {"evaluate": _evaluate, "tune": _tune, "fwa": _fwa, "stability": _stability}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
