"""Closed-loop evaluation of a data-driven run on its own robot: the corrector against the classical fixes.

``python -m snake_rl.evaluation RUN_DIR [--trajectories FILE.yaml] [--plant SEED] [--seeds N]``
rebuilds the run's robot from its database (``plant`` + ``plant_seed``, :func:`snake_rl.data.build.make_plant`;
``--plant SEED`` another robot of the same kind: transfer), its controller and nominal arm, then runs in
ONE batched closed loop (:func:`snake_rl.evaluation.closed_loop.compare_methods`) on every trajectory:

* ``pid``: the database's controller tracking the desired path (the paper's column);
* ``calibrated``: the same controller with the kinematics identified by least squares from the
  database's (reading, measured tip) pairs of the train rows (:mod:`snake_rl.controllers.calibration`);
* ``corrector``: the controller whose set-point is the learned corrector applied to the desired path;
* ``calibrated+corrector``: the corrector's correction added to the calibrated set-point (the
  corrector was trained on the plain controller's data, so this is a composition, not a retrained residual).

The trajectories: a YAML list of ``{name: <make_trajectory name>, duration: s, <keyword arguments>}``
(default :data:`DEFAULT_TRAJECTORIES`), or database rows (``--rows``). ``--seeds N`` repeats every
trajectory under N tracker-noise draws (pooled). ``--sample-dt``: how often the set-point methods
are queried and the errors sampled (default 0.1 s: a corrector held over the database's 1 s would
lag the path by up to a sample).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import torch
import yaml

from snake_rl.controllers.calibration import calibrate
from snake_rl.data.build import make_arm, make_controller, make_plant
from snake_rl.errors import ConfigError
from snake_rl.evaluation.closed_loop import calibrated_setpoint, compare_methods, corrector_setpoint, methods_table
from snake_rl.tasks.spec import DEFAULT_TRAJECTORIES, METHODS, QUERY_DT
from snake_rl.trajectories import make_trajectory


def load_trajectory_file(path: Path) -> list[tuple[str, Any, float]]:
    """``[(name, Trajectory, duration)]`` of a trajectory YAML file (errors name the entry and the field)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--trajectories: {path} is not a file")
    entries = yaml.safe_load(path.read_text())
    if not isinstance(entries, list) or not entries:
        raise ConfigError(
            f"--trajectories: {path} must hold a non-empty YAML list of {{name: ..., duration: ..., ...}}"
        )
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict) or "name" not in e or "duration" not in e:
            raise ConfigError(f"--trajectories {path}, entry {i}: needs the keys name and duration, got {e!r}")
        kw = dict(e)
        name, duration = kw.pop("name"), kw.pop("duration")
        if not (isinstance(duration, (int, float)) and duration > 0):
            raise ConfigError(f"--trajectories {path}, entry {i}: duration must be a number > 0 (s), got {duration!r}")
        try:
            tr = make_trajectory(name, **kw)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"--trajectories {path}, entry {i} ({name}): {exc}") from exc
        out.append((f"{i}:{name}", tr, float(duration)))
    return out


def robot_factory(build: dict, seed: Optional[int] = None):
    """``n_rows -> Plant``: the database's robot (``build``'s plant) drawn with ``seed`` (None: the
    database's own ``plant_seed``; another seed: a transfer robot)."""
    seed = int(build.get("plant_seed", 0)) if seed is None else int(seed)
    return lambda n: make_plant({**build, "plant_seed": seed})


def controller_factory(build: dict):
    """``nominal dyn -> Controller``: the database's controller (its kind, period and parameters)."""
    return lambda m: make_controller(build["controller"], m, build["control_dt"], build.get("controller_params"))[0]


def run_methods(
    db, train_rows: list[int], trajectories: list, args, factories: dict, default=None, note: str = ""
) -> tuple[str, dict]:
    """The chosen methods (``args.methods``, default ``default`` or every one of ``factories``) in one
    batched closed loop on the run's robot (see the module docstring).

    ``factories``: ``{name: f(trajectories, duration, calibrated) -> SetpointMethod}`` (one trajectory
    per batch row of the method; ``calibrated`` the calibrated controller's method, computed when a
    chosen name contains ``calibrated``). ``note`` ends the header line.
    """
    build = db.meta["config"]
    dyn = make_arm(build)
    seed = int(build.get("plant_seed", 0)) if args.plant is None else int(args.plant)
    n_seeds = int(args.seeds)
    if n_seeds < 1:
        raise ConfigError(f"--seeds must be an integer >= 1, got {n_seeds}")
    names = [n for n, _, _ in trajectories for _ in range(n_seeds)]
    trs = [t for _, t, _ in trajectories for _ in range(n_seeds)]
    durs = [d for _, _, d in trajectories for _ in range(n_seeds)]
    duration = float(args.duration or max(durs))
    durs = [min(d, duration) for d in durs]
    allowed = tuple(factories)
    chosen = [m.strip() for m in (args.methods or ",".join(default or allowed)).split(",")]
    bad = [m for m in chosen if m not in allowed]
    if bad or not chosen:
        raise ConfigError(f"--methods must be a comma-separated subset of {allowed}, got {args.methods!r}")
    s = db.samples[torch.tensor(train_rows)]
    model = None
    if any("calibrated" in m for m in chosen):
        model = calibrate(dyn, s.get("q"), s.get("x_meas"))
    cal = calibrated_setpoint(model) if model is not None else None
    query_dt = float(args.sample_dt or build["sample_dt"])
    methods = {m: factories[m](trs, duration, cal) for m in chosen}
    res = compare_methods(
        methods,
        dyn,
        robot_factory(build, seed),
        controller_factory(build),
        trs,
        duration,
        build["control_dt"],
        query_dt,
        names=names,
        durations=durs,
        generator=torch.Generator().manual_seed(int(args.noise_seed)),
    )
    res["robot"] = {
        "plant": dict(build.get("plant") or {}).get("name", "ideal"),
        "plant_seed": seed,
        "database_plant_seed": int(build.get("plant_seed", 0)),
    }
    if model is not None:
        res["calibration"] = model.to_dict()
    text = (
        f"Closed loop on robot plant_seed={seed} ({res['robot']['plant']} plant; the database's robot is "
        f"plant_seed={res['robot']['database_plant_seed']}), {build['controller']}, {duration:g} s, "
        f"set-points and samples every {query_dt:g} s, {n_seeds} tracker-noise draw(s) per trajectory{note}"
        + (
            f"; calibration residual {1e3 * model.rms_before:.3f} -> {1e3 * model.rms_after:.3f} mm RMS per axis"
            if model is not None
            else ""
        )
        + "\n\n"
        + methods_table(res)
        + "\n"
    )
    return text, res


def evaluate_methods(actor, spec, low, high, db, train_rows: list[int], trajectories: list, args) -> tuple[str, dict]:
    """Every method of :data:`METHODS` (or ``args.methods``) on ``trajectories`` (see the module docstring)."""
    sample_dt = float(db.meta["config"]["sample_dt"])  # the corrector's velocity feature uses the training sample time

    def cor(trs, duration, base=None):
        return corrector_setpoint(actor, spec, trs, duration, sample_dt, low, high, base=base)

    factories = {
        "pid": lambda trs, d, cal: None,
        "calibrated": lambda trs, d, cal: cal,
        "corrector": lambda trs, d, cal: cor(trs, d),
        "calibrated+corrector": lambda trs, d, cal: cor(trs, d, cal) if cal else None,
    }
    note = f", corrector input={spec.inputs} action={spec.action}"
    text, res = run_methods(db, train_rows, trajectories, args, factories, METHODS, note)
    res["corrector"] = {"input": spec.inputs, "action": spec.action, "velocity_scale": spec.velocity_scale}
    return text, res


__all__ = [
    "DEFAULT_TRAJECTORIES",
    "METHODS",
    "QUERY_DT",
    "load_trajectory_file",
    "evaluate_methods",
    "run_methods",
    "robot_factory",
    "controller_factory",
]
