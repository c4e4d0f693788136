"""The simulation of the database build (torch): the arm, the robot, the controller, the closed loops, the write.

:func:`build_database` is what ``python -m snake_rl.data.build`` (:mod:`snake_rl.data.build`, the
torch-free command line) runs once its config is valid; the steps are listed in that module's
docstring. Every name here is importable from :mod:`snake_rl.data.build` too
(``from snake_rl.data.build import make_arm``), imported from here at first use.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Optional

import torch
from tensordict import TensorDict

import snake_rl.controllers as ctl
from snake_rl.controllers import closed_loop
from snake_rl.controllers.plant import GuardedDynamics, Plant
from snake_rl.controllers.tuning import fwa_bpnn_pid
from snake_rl.data import build_config, schema
from snake_rl.data.build_config import CONTROLLERS, BuildConfigError
from snake_rl.data.storage import is_database_dir, write_database
from snake_rl.dtypes import float_dtype
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.errors import UserError
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

#: Keys of :func:`closed_loop`'s result stored in the database's ``samples``.
RECORDED = tuple(schema.SAMPLE_VECTORS) + schema.SAMPLE_SCALARS


class SetpointPerturbation:
    """Exploratory set-point offsets: ``x_set_k = x_des_k + o_k`` on the perturbed rows.

    ``o_k = rho o_{k-1} + sqrt(1 - rho^2) sigma w_k`` (w_k standard normal, o_0 = sigma w_0): a
    stationary AR(1) process with std ``sigma`` per coordinate and correlation ``rho`` between
    consecutive samples. Called by :func:`closed_loop` at every sample time.

    Args:
        sigma: std of the offset per coordinate (m, >= 0).
        rho: correlation between consecutive samples, in [0, 1).
        mask: (B,) bool, the rows that are perturbed.
        generator: the random source.
    """

    def __init__(self, sigma: float, rho: float, mask: torch.Tensor, generator: torch.Generator) -> None:
        self.sigma, self.rho, self.mask, self.generator = float(sigma), float(rho), mask, generator
        self.offset: Optional[torch.Tensor] = None

    def __call__(self, t: float, x_meas: torch.Tensor, x_des: torch.Tensor) -> torch.Tensor:
        w = torch.randn(x_des.shape, generator=self.generator, dtype=x_des.dtype, device=x_des.device)
        if self.offset is None:
            self.offset = self.sigma * w
        else:
            self.offset = self.rho * self.offset + math.sqrt(1.0 - self.rho**2) * self.sigma * w
        return x_des + self.offset * self.mask.to(x_des).unsqueeze(-1)


class DatabaseExistsError(UserError, FileExistsError):
    """``out`` already holds something and ``overwrite`` is false."""


def failed_rows(td: TensorDict, guard: GuardedDynamics, max_tip_error: Optional[float]) -> dict[int, str]:
    """``{row: reason}`` of the rows that failed: a non-finite state or recorded value, or a true tip
    error above ``max_tip_error`` metres (None: no error limit)."""
    out = {}
    err = (td.get("x_tip") - td.get("x_des")).norm(dim=-1)  # (B, T)
    finite = torch.ones(td.shape[0], dtype=torch.bool)
    for key in RECORDED:
        x = td.get(key)
        finite &= torch.isfinite(x.reshape(x.shape[0], -1)).all(-1)
    for i in range(td.shape[0]):
        if bool(guard.failed[i]):
            out[i] = f"non-finite state at t = {float(guard.failed_at[i]):.2f} s"
        elif not bool(finite[i]):
            out[i] = "non-finite recorded values"
        elif max_tip_error is not None and float(err[i].max()) > max_tip_error:
            k = int(err[i].argmax())
            out[i] = (
                f"tip error {float(err[i, k]):.4g} m > max_tip_error {max_tip_error} m at t = {float(td.get('t')[i, k]):.2f} s"
            )
    return out


def make_arm(cfg: dict):
    """``SnakeDynamics`` (float64) from ``cfg["arm"]``, ``integrator`` and ``substeps``."""
    arm = dict(cfg.get("arm") or {})
    params = SnakeParams(**arm)
    return SnakeDynamics(
        params, dtype=torch.float64, integrator=cfg.get("integrator", "rk4"), substeps=int(cfg.get("substeps", 1))
    )


def make_plant(cfg: dict):
    """The robot of ``cfg`` (:class:`~snake_rl.controllers.plant.Plant`): ``plant`` drawn with ``plant_seed``
    around the nominal ``arm``, with the build's ``integrator`` and ``substeps`` (float64)."""
    return Plant(
        build_config.plant_config(cfg),
        SnakeParams(**dict(cfg.get("arm") or {})),
        int(cfg.get("plant_seed", 0)),
        dtype=torch.float64,
        integrator=cfg.get("integrator", "rk4"),
        substeps=int(cfg.get("substeps", 1)),
    )


def make_controller(name: str, dyn, control_dt: float, params: Optional[dict] = None):
    """``(controller, info)``: the data-generating controller ``name`` of :mod:`snake_rl.controllers`.

    ``params`` are its keyword arguments: for ``pid`` those of :class:`~snake_rl.controllers.PID`
    (``model`` defaults to the plant), for ``computed_torque`` those of
    :class:`~snake_rl.controllers.ComputedTorque`, for ``fwa_bpnn_pid`` those of
    :func:`snake_rl.controllers.tuning.fwa_bpnn_pid` (``path``: a saved tuning to load, or where to
    save a new one; the FWA tuning budget). ``info`` (JSON-ready) describes the tuning, if any.
    """
    params = dict(params or {})
    if name == "pid":
        params.setdefault("model", dyn)
        return ctl.PID(dyn.n_dof, dt=control_dt, **params), {}
    if name == "computed_torque":
        return ctl.ComputedTorque(dyn, dt=control_dt, **params), {}
    if name == "fwa_bpnn_pid":
        controller, tuned = fwa_bpnn_pid(dyn, dt=control_dt, **params)
        info = {
            "fwa": {
                k: getattr(tuned, k)
                for k in ("fitness", "baseline_fitness", "n_evals", "lr", "momentum")
                if hasattr(tuned, k)
            }
        }
        return controller, info
    raise BuildConfigError(f"config field controller must be one of {CONTROLLERS}, got {name!r}")


def simulate(cfg) -> tuple[TensorDict, list[str], list[dict], dict]:
    """Run the closed loops of a (validated) config; returns ``(samples, names, params, info)``.

    ``samples`` has batch ``(n_rows, T)`` and the float keys of the database, in ``cfg["dtype"]``;
    ``info`` holds timings (s), the failed rows and the number of control steps. torch's thread
    count is set to ``num_threads`` for the run and restored afterwards.
    """
    c = build_config.validate(cfg)
    threads = torch.get_num_threads()
    if c.get("num_threads"):
        torch.set_num_threads(int(c["num_threads"]))
    try:
        return _simulate(c)
    finally:
        torch.set_num_threads(threads)


def _simulate(c: dict) -> tuple[TensorDict, list[str], list[dict], dict]:
    t_start = time.perf_counter()
    dyn = make_arm(c)
    tcfg = TrajectorySetConfig.from_dict(c.get("trajectories"))
    trajs, names, tparams = make_trajectory_set(c["n_trajectories"], dyn.params.reach, c["duration"], c["seed"], tcfg)
    controller, controller_info = make_controller(c["controller"], dyn, c["control_dt"], c.get("controller_params"))
    gen = torch.Generator().manual_seed(int(c["seed"]) + 1)  # noise stream, separate from the trajectory draws
    sp = c["setpoint"]
    setpoint_fn = None
    if sp.get("noise", 0.0) > 0:
        mask = torch.rand(len(trajs), generator=gen) < sp.get("fraction", 1.0)
        if tcfg.include_circle and not sp.get("perturb_circle", False):
            mask[0] = False
        setpoint_fn = SetpointPerturbation(sp["noise"], sp.get("correlation", 0.0), mask, gen)
    plant = make_plant(c)
    guard = plant.dyn = GuardedDynamics(plant.dyn, len(trajs))
    t_sim = time.perf_counter()
    td = closed_loop(
        dyn,
        controller,
        trajs,
        duration=c["duration"],
        control_dt=c["control_dt"],
        sample_dt=c["sample_dt"],
        sensor_noise=c["sensor_noise"],
        setpoint_fn=setpoint_fn,
        generator=gen,
        progress=bool(c.get("progress", True)),
        setpoint_hold=sp.get("hold", "offset"),
        reach_margin=tcfg.reach_margin,
        plant=plant,
        backend=c.get("backend", "auto"),
    )
    t_end = time.perf_counter()
    dtype = float_dtype(c["dtype"])
    missing = [k for k in RECORDED if k not in td.keys()]
    if missing:
        raise KeyError(f"closed_loop result lacks keys {missing}; it has {sorted(td.keys())}")
    fails = failed_rows(td, guard, c["failures"]["max_tip_error"])
    failed = [{"drawn_index": i, "name": names[i], "params": tparams[i], "reason": r} for i, r in fails.items()]
    if fails and c["failures"]["policy"] == "error":
        raise FloatingPointError(f"{len(fails)} closed loop(s) failed (failures.policy=error): {failed}")
    keep = [i for i in range(len(trajs)) if i not in fails]
    if not keep:
        raise FloatingPointError(f"every closed loop failed: {failed}")
    if fails:
        warnings.warn(
            f"dropped {len(fails)} failed closed loop(s) of {len(trajs)}: "
            + "; ".join(f"row {f['drawn_index']} ({f['name']}): {f['reason']}" for f in failed),
            stacklevel=2,
        )
    perturbed = set() if setpoint_fn is None else set(setpoint_fn.mask.nonzero().flatten().tolist())
    td = td[torch.tensor(keep)]
    samples = TensorDict({k: td.get(k).to(dtype) for k in RECORDED}, batch_size=td.batch_size)
    info = {
        "controller": controller_info,
        "setup_s": t_sim - t_start,
        "simulate_s": t_end - t_sim,
        "n_drawn": len(trajs),
        "n_rows": len(keep),
        "drawn_index": keep,
        "failed": failed,
        "control_steps": int(round(c["duration"] / c["control_dt"])),
        "perturbed_rows": [row for row, i in enumerate(keep) if i in perturbed],
    }
    return samples, [names[i] for i in keep], [tparams[i] for i in keep], info


def check_out(out: Path, overwrite: bool) -> None:
    """Refuse an ``out`` the build may not write: one that exists without ``overwrite``, and, even with
    ``overwrite``, a file or a non-empty directory that is not a database (``write_database`` only ever
    replaces a database). Raises :class:`DatabaseExistsError` naming ``out``."""
    if not out.exists():
        return
    if not overwrite:
        raise DatabaseExistsError(
            f"out: {out} already exists and is left as it is; pass overwrite=true to replace it, or choose another out"
        )
    if not out.is_dir():
        raise DatabaseExistsError(
            f"out: {out} exists and is not a directory; overwrite=true only replaces a database, choose another out"
        )
    if not is_database_dir(out) and any(out.iterdir()):
        raise DatabaseExistsError(
            f"out: {out} is a non-empty directory without database.json (not a database) and is left as it is; "
            "overwrite=true only replaces a database, choose another out"
        )


def build_database(cfg) -> Path:
    """Simulate and write the database of ``cfg`` (the steps: :mod:`snake_rl.data.build`); returns its path."""
    c = build_config.validate(cfg)
    out = Path(c["out"])
    check_out(out, bool(c.get("overwrite", False)))  # fail before minutes of simulation
    samples, names, tparams, info = simulate(c)
    return write_database(
        samples,
        out,
        samples_per_episode=c["samples_per_episode"],
        sample_dt=c["sample_dt"],
        trajectory_names=names,
        action_key=c["action_key"],
        config=c,
        seed=c["seed"],
        overwrite=bool(c.get("overwrite", False)),
        extra={"trajectory_params": tparams, "build": info},
    )


__all__ = [
    "RECORDED",
    "SetpointPerturbation",
    "DatabaseExistsError",
    "GuardedDynamics",
    "failed_rows",
    "make_arm",
    "make_plant",
    "make_controller",
    "simulate",
    "check_out",
    "build_database",
]
