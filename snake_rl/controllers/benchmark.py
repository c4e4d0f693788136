"""Command line: tune the FWA-BPNN-PID and measure the classical controllers on a trajectory.

    python -m snake_rl.controllers.benchmark tune [--out FILE.json] [--write-default] [--max-evals 60]
    python -m snake_rl.controllers.benchmark tune --plant realistic --trajectory-set 4 --start ideal \\
        --write-preset realistic     # the FWA on the realistic robot (docs/plant.md)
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
from snake_rl.controllers.plant import Plant, PlantConfig
from snake_rl.controllers.simulate import closed_loop, tracking_errors
from snake_rl.controllers.tuning import TUNINGS, TunedBPNN, default_fwa_bpnn_pid, shipped_tuning, tune_bpnn_pid
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.kinematics import solve_ik
from snake_rl.trajectories import Circle, make_trajectory
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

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


def tuning_trajectories(args, reach: float) -> list:
    """The tuning paths: ``--trajectory`` (one make_trajectory name), or with ``--trajectory-set N``
    the database generator's first N varied paths (no circle) drawn with ``--trajectory-seed``."""
    if not args.trajectory_set:
        return [make_trajectory(args.trajectory)]
    cfg = TrajectorySetConfig(include_circle=False)
    trajs, _, _ = make_trajectory_set(args.trajectory_set, reach, args.duration, args.trajectory_seed, cfg)
    return trajs


def _tune(args) -> int:
    if args.write_default and (args.plant != "ideal" or args.write_preset):
        raise SystemExit("--write-default rewrites the ideal tuning: use it with --plant ideal and no --write-preset")
    torch.set_num_threads(args.threads)
    nominal = SnakeParams(**ARM10)
    dyn = SnakeDynamics(nominal)
    plant = None
    if args.plant == "realistic":
        plant = Plant(PlantConfig(), nominal, args.plant_seed)
    trajs = tuning_trajectories(args, nominal.reach)
    start = shipped_tuning(args.start) if args.start != "none" else None
    t0 = time.perf_counter()
    c0 = time.process_time()
    tuned = tune_bpnn_pid(
        dyn,
        trajectory=trajs if len(trajs) > 1 else trajs[0],
        duration=args.duration,
        max_evals=args.max_evals,
        n_fireworks=args.n_fireworks,
        n_sparks=args.n_sparks,
        n_gaussian=args.n_gaussian,
        seed=args.seed,
        progress=True,
        plant=plant,
        start=start,
        gain_range=args.gain_range,
    )
    tuned.meta["command"] = "python -m snake_rl.controllers.benchmark " + " ".join(sys.argv[1:])
    tuned.meta["wall_s"] = round(time.perf_counter() - t0, 1)
    tuned.meta["cpu_s"] = round(time.process_time() - c0, 1)
    if args.start != "none":
        tuned.meta["start"] = args.start
    if args.trajectory_set:
        tuned.meta["trajectory_set"] = {"n": args.trajectory_set, "seed": args.trajectory_seed, "include_circle": False}
    print(
        f"ITAE {tuned.baseline_fitness:.6g} (default) -> {tuned.fitness:.6g} (tuned), lr {tuned.lr:.4g}, "
        f"momentum {tuned.momentum:.4g}, {tuned.n_evals} evaluations, {tuned.meta['wall_s']} s wall, "
        f"{tuned.meta['cpu_s']} s CPU"
        + (f"; start ({args.start}) ITAE {tuned.meta['start_fitness']:.6g}" if start is not None else "")
        + (f"; gain scale {tuned.meta['gain_scale']}" if "gain_scale" in tuned.meta else "")
    )
    if args.out:
        print("saved", tuned.save(args.out))
    if args.write_default:
        write_preset(tuned, "ideal", DEFAULT_MODULE)
    elif args.write_preset:
        write_preset(tuned, args.write_preset)
    return 0


def write_preset(tuned: TunedBPNN, name: str, target: Path = None, note: str = "") -> Path:
    """Rewrite the module of the shipped tuning ``name`` (default its file in this package) with ``tuned``."""
    if name not in TUNINGS:
        raise SystemExit(f"the tuning name must be one of {sorted(TUNINGS)}, got {name!r}")
    target = target or Path(__file__).with_name(TUNINGS[name].rsplit(".", 1)[1] + ".py")
    target.write_text(
        f'"""FWA-BPNN-PID parameters shipped with the package: the tuning ``{name}`` '
        "(``default_fwa_bpnn_pid(..., tuning=...)``).\n\n"
        f'Generated by ``{tuned.meta["command"]}``{note}; do not edit by hand.\n"""\n\n'
        f"TUNED = {pprint.pformat(tuned.to_dict(), width=110, sort_dicts=True)}\n"
    )
    print("wrote", target)
    return target


def _preset(args) -> int:
    """Ship a saved tuning (a ``tune --out`` file) as the preset ``--name``."""
    tuned = TunedBPNN.load(args.file)
    if "command" not in tuned.meta:
        raise SystemExit(f"{args.file}: no meta.command (not written by `benchmark tune --out`)")
    write_preset(
        tuned, args.name, note=f", saved with --out and shipped by ``benchmark preset {args.file} --name {args.name}``"
    )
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
    boxes = [("default", c)]
    if args.tuning:
        boxes.append((f"tuning={args.tuning}", BPNNConfig(**shipped_tuning(args.tuning).config)))
    for label, cfg in boxes:
        box = ((cfg.kp_min, cfg.kp_max), (cfg.ki_min, cfg.ki_max), (cfg.kd_min, cfg.kd_max))
        grid = [torch.linspace(lo, hi, 7).tolist() for lo, hi in box]
        for delay in (0, 1, 2):
            worst = {
                g: max(rho_delayed(kp, ki, kd, g, delay, dt) for kp, ki, kd in itertools.product(*grid))
                for g in (0.5, 1.0, 1.5, 2.0)
            }
            cells = ", ".join(f"g={g:g}: {r:.4f}" for g, r in worst.items())
            print(f"BPNN-PID box {label} {tuple(tuple(round(x, 3) for x in b) for b in box)}, delay {delay}: {cells}")
    return 0


def rho_delayed(kp: float, ki: float, kd: float, g: float, delay: int, dt: float) -> float:
    """Spectral radius of the frozen incremental PID on e'' = g v (ZOH) when the controller reads the
    error ``delay`` control periods late (the realistic plant's control_delay)."""
    n_hist = delay + 3
    dim = 3 + n_hist  # position error, its rate, v, readings e_k .. e_{k - n_hist + 1}
    A = torch.zeros(dim, dim, dtype=torch.float64)
    for j in range(dim):
        s = torch.zeros(dim, dtype=torch.float64)
        s[j] = 1.0
        p, pd, v, h = s[0], s[1], s[2], s[3:]
        hist = torch.cat([(-p).view(1), h[:-1]])
        e0, e1, e2 = hist[delay], hist[delay + 1], hist[delay + 2]
        vn = v + kp * (e0 - e1) + ki * dt * e0 + kd * (e0 - 2 * e1 + e2) / dt
        A[:, j] = torch.cat(
            [(p + dt * pd + 0.5 * dt * dt * g * vn).view(1), (pd + dt * g * vn).view(1), vn.view(1), hist]
        )
    return float(torch.linalg.eigvals(A).abs().max())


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
    t.add_argument(
        "--trajectory-set", type=int, default=0, help="tune on N paths of the database generator instead (no circle)"
    )
    t.add_argument("--trajectory-seed", type=int, default=1, help="draw seed of --trajectory-set (the database: 0)")
    t.add_argument("--duration", type=float, default=2.0)
    t.add_argument("--max-evals", type=int, default=60)
    t.add_argument("--n-fireworks", type=int, default=4)
    t.add_argument("--n-sparks", type=int, default=16)
    t.add_argument("--n-gaussian", type=int, default=2)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--plant", choices=("ideal", "realistic"), default="ideal", help="the robot tuned on")
    t.add_argument("--plant-seed", type=int, default=0, help="seed of the realistic robot")
    t.add_argument(
        "--start",
        choices=[*sorted(TUNINGS), "none"],
        default="none",
        help="a shipped tuning used as one more initial firework, or none",
    )
    t.add_argument("--gain-range", type=float, default=None, help="also search log10 multipliers of the gain box")
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--out", default=None)
    t.add_argument("--write-default", action="store_true", help=f"rewrite {DEFAULT_MODULE.name}")
    t.add_argument(  # a choice: a wrong name is refused before the tuning's minutes, not after
        "--write-preset", choices=sorted(TUNINGS), default=None, help="rewrite the module of this shipped tuning"
    )
    w = sub.add_parser("preset", help="ship a saved tuning (a `tune --out` file) as a named preset")
    w.add_argument("file", help="a TunedBPNN JSON file written by `tune --out`")
    w.add_argument("--name", required=True, choices=sorted(TUNINGS), help="the shipped tuning it replaces")
    f = sub.add_parser("fwa", help="FWA variants on benchmark functions")
    f.add_argument("--max-evals", type=int, default=20_000)
    f.add_argument("--seeds", type=int, default=5)
    s = sub.add_parser("stability", help="mass-matrix spread and discrete stability of the PID designs")
    s.add_argument("--control-dt", type=float, default=0.01)
    s.add_argument("--tuning", choices=sorted(TUNINGS), default=None, help="also the gain box of this shipped tuning")
    args = p.parse_args(argv)
    cmds = {"evaluate": _evaluate, "tune": _tune, "preset": _preset, "fwa": _fwa, "stability": _stability}
    return cmds[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
