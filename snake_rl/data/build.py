"""Build the PID trajectory database: ``python -m snake_rl.data.build out=DIR n_trajectories=N``.

The Hydra config is ``conf/data_build.yaml`` (every field documented there) on the structured
schema :mod:`snake_rl.data.build_config`, with the robot from the ``plant`` group
(``conf/plant/``: ``ideal`` | ``realistic``, :class:`~snake_rl.controllers.plant.PlantConfig`).
The build

1. makes the nominal arm (``arm.*``: by default the paper's 10 links of 0.1 m and 0.1 kg), the
   robot (:func:`make_plant`: ``plant`` drawn with ``plant_seed``; the controller never sees its
   true parameters, only its readings) and the
   trajectory set (:func:`~snake_rl.trajectories.sets.make_trajectory_set`: the paper's circle
   plus ``n_trajectories`` varied ones, seeded by ``seed``);
2. makes the controller (``controller``: ``fwa_bpnn_pid`` | ``pid`` | ``computed_torque``, with
   ``controller_params`` as keyword arguments) from :mod:`snake_rl.controllers` on the nominal arm;
3. runs every trajectory as ONE batch through :func:`snake_rl.controllers.closed_loop` at
   ``control_dt``, recording every ``sample_dt`` (T = duration / sample_dt + 1 samples), with
   optional sensor noise and exploratory set-point perturbations (``setpoint.*``:
   :class:`SetpointPerturbation`);
4. drops the rows whose closed loop failed (``failures.*``: a non-finite state, caught by
   :class:`GuardedDynamics` without stopping the other rows, or a tip error above
   ``failures.max_tip_error``), listing them in the metadata (``extra.build.failed``), or aborts
   with ``failures.policy=error``;
5. writes the database atomically (:func:`~snake_rl.data.storage.write_database`) to ``out``; its
   metadata's ``config`` holds ``plant`` and ``plant_seed``, from which :func:`make_plant` rebuilds
   the same robot.
"""

from __future__ import annotations

import importlib.resources
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Mapping, Optional

import hydra
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

import snake_rl.controllers as ctl
from snake_rl.composition import check_composes
from snake_rl.controllers import closed_loop
from snake_rl.controllers.plant import GuardedDynamics, Plant
from snake_rl.controllers.tuning import fwa_bpnn_pid
from snake_rl.data import build_config, schema
from snake_rl.data.build_config import CONTROLLERS, BuildConfigError
from snake_rl.data.storage import is_database_dir, write_database
from snake_rl.dtypes import float_dtype
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.errors import UserError, debug_requested, report_and_exit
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


#: The build's config directory (the top-level ``conf/``, shipped as the package ``snake_rl.conf``;
#: the ``plant`` group lives in ``conf/plant/``) and its Hydra config file.
CONF_DIR = Path(str(importlib.resources.files("snake_rl.conf")))
CONFIG_FILE = CONF_DIR / "data_build.yaml"


class DatabaseExistsError(UserError, FileExistsError):
    """``out`` already holds something and ``overwrite`` is false."""


def default_config(overrides: Optional[Mapping | list] = None) -> dict:
    """``conf/data_build.yaml`` composed on its schema (without ``hydra``) with ``overrides``, as a plain dict.

    ``overrides`` is a nested mapping (``{"arm": {"n_links": 3}}``) or a list of ``"key=value"``
    strings (``["arm.n_links=3", "out=db", "plant=realistic"]``; ``plant=NAME`` picks the group
    file ``conf/plant/NAME.yaml``). Needs no Hydra state, so it can be called from inside another
    Hydra app (e.g. the training entry point building a missing database). Not range-checked:
    :func:`validate_config` does that.
    """
    base = OmegaConf.load(CONFIG_FILE)
    base.pop("hydra", None)
    defaults = list(base.pop("defaults", []))
    plant = next((d["plant"] for d in defaults if hasattr(d, "get") and "plant" in d), "ideal")
    dotlist = []
    extra = OmegaConf.create({})
    if isinstance(overrides, Mapping):
        extra = OmegaConf.create(dict(overrides))
    elif overrides is not None:
        for o in (str(o).lstrip("+") for o in overrides):
            if o.startswith("plant="):
                plant = o.split("=", 1)[1]
            else:
                dotlist.append(o)
    group = CONF_DIR / "plant" / f"{plant}.yaml"
    if not group.is_file():
        names = sorted(p.stem for p in (CONF_DIR / "plant").glob("*.yaml"))
        raise BuildConfigError(f"plant: no config {plant!r} in {CONF_DIR / 'plant'}; allowed {names}")
    plant_node = OmegaConf.load(group)
    plant_node.pop("defaults", None)
    cfg = build_config.to_schema(OmegaConf.merge(OmegaConf.create({"plant": plant_node}), base))
    try:
        cfg = OmegaConf.merge(cfg, extra, OmegaConf.from_dotlist(dotlist))
    except Exception as exc:  # omegaconf's errors name the key
        raise BuildConfigError(str(exc)) from exc
    return OmegaConf.to_container(cfg, resolve=True)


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


def validate_config(cfg) -> dict:
    """The build config as a plain dict, checked by :func:`snake_rl.data.build_config.validate`."""
    return build_config.validate(cfg)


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
    c = validate_config(cfg)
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
    """Simulate and write the database of ``cfg`` (see the module docstring); returns its path."""
    c = validate_config(cfg)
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


@hydra.main(version_base="1.3", config_path="pkg://snake_rl.conf", config_name="data_build")
def _run(cfg) -> None:
    t0 = time.perf_counter()
    try:
        path = build_database(cfg)
    except (UserError, FileExistsError) as err:  # a bad config or an existing out: the message, not a traceback
        if debug_requested():  # (FileExistsError: ``out`` appeared or changed while the build simulated)
            raise
        report_and_exit("snake_rl.data.build", err)
    print(f"wrote {path} in {time.perf_counter() - t0:.1f} s")


def main() -> None:
    """``python -m snake_rl.data.build`` / ``snake-rl-build-db``: register the schema, then run Hydra."""
    build_config.register_configs()
    check_composes("snake_rl.data.build", "snake_rl.conf", "data_build", sys.argv[1:])
    _run()


if __name__ == "__main__":
    main()
