"""Structured config of ``python -m snake_rl.data.build``: the schema behind ``conf/data_build.yaml``.

``conf/data_build.yaml`` is merged onto :class:`BuildConfig` (registered in Hydra's ConfigStore as
``data_build_schema``), so an unknown key or a wrongly typed value is refused when the config is
composed, naming the full key. The ``plant`` group (``conf/plant/<name>.yaml``, merged onto
:class:`~snake_rl.controllers.plant.PlantConfig`) picks the robot. Ranges, choices and cross-field
rules are checked in one place, :func:`validate`, which also accepts a plain dict (a stored
database's config): it is merged onto the schema first.

Torch-free (``tests/test_layers.py``, ``TORCH_FREE``): the options it checks come from
:mod:`snake_rl.controllers.plant_config`, :mod:`snake_rl.trajectories.set_config`,
:mod:`snake_rl.data.sample_keys`, :mod:`snake_rl.dynamics.params` and :mod:`snake_rl.options`, so
a refused build config imports no torch (``docs/benchmarks.md``, "Start-up time of the command-line tools").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from snake_rl.controllers.plant_config import PlantConfig
from snake_rl.data import sample_keys
from snake_rl.dynamics.params import INTEGRATORS, KINEMATICS, SnakeParams
from snake_rl.errors import ConfigError
from snake_rl.options import FLOAT_DTYPE_NAMES
from snake_rl.options import LOOP_BACKENDS as BACKENDS
from snake_rl.trajectories.set_config import TrajectorySetConfig

CONTROLLERS = ("fwa_bpnn_pid", "pid", "computed_torque")
DTYPES = FLOAT_DTYPE_NAMES
FAILURE_POLICIES = ("drop", "error")
SETPOINT_HOLDS = ("offset", "value")


class BuildConfigError(ConfigError):
    """A build config value out of its allowed range; the message names the field."""


@dataclass
class ArmConfig:
    """:class:`~snake_rl.dynamics.SnakeParams` of the nominal arm (floats or one value per link / coordinate)."""

    n_links: int = 10
    link_length: Any = 0.1
    link_mass: Any = 0.1
    gravity: float = 9.81
    armature: Any = 1.0e-3
    damping: Any = 0.0
    kinematics: str = "rigid"


@dataclass
class SetpointConfig:
    """Exploratory set-point perturbations (:class:`~snake_rl.data.builder.SetpointPerturbation`)."""

    noise: float = 0.0
    correlation: float = 0.9
    fraction: float = 1.0
    perturb_circle: bool = False
    hold: str = "offset"


@dataclass
class FailuresConfig:
    """What happens to a row whose closed loop failed."""

    policy: str = "drop"
    max_tip_error: Optional[float] = 0.1


_T = TrajectorySetConfig()


@dataclass
class TrajectoriesConfig:
    """:class:`~snake_rl.trajectories.sets.TrajectorySetConfig` (ranges as ``[low, high]`` lists)."""

    include_circle: bool = _T.include_circle
    mix: Dict[str, float] = field(default_factory=lambda: dict(_T.mix))
    center_y: List[float] = field(default_factory=lambda: list(_T.center_y))
    center_offset: float = _T.center_offset
    size: List[float] = field(default_factory=lambda: list(_T.size))
    aspect: List[float] = field(default_factory=lambda: list(_T.aspect))
    period: List[float] = field(default_factory=lambda: list(_T.period))
    planes: List[str] = field(default_factory=lambda: list(_T.planes))
    helix_pitch: List[float] = field(default_factory=lambda: list(_T.helix_pitch))
    spline_knot_dt: float = _T.spline_knot_dt
    spline_max_step: float = _T.spline_max_step
    reach_margin: float = _T.reach_margin
    floor: Optional[float] = _T.floor
    max_tries: int = _T.max_tries


@dataclass
class BuildConfig:
    """The database build; every field is documented in ``conf/data_build.yaml`` and ``docs/data.md``."""

    out: str = MISSING
    overwrite: bool = False
    n_trajectories: int = 100
    seed: int = 0
    controller: str = "fwa_bpnn_pid"
    controller_params: Dict[str, Any] = field(default_factory=dict)
    arm: ArmConfig = field(default_factory=ArmConfig)
    plant: PlantConfig = field(default_factory=PlantConfig.ideal)
    plant_seed: int = 0
    integrator: str = "rk4"
    substeps: int = 1
    duration: float = 100.0
    control_dt: float = 0.01
    sample_dt: float = 1.0
    samples_per_episode: Optional[int] = None
    sensor_noise: float = 0.0
    setpoint: SetpointConfig = field(default_factory=SetpointConfig)
    failures: FailuresConfig = field(default_factory=FailuresConfig)
    action_key: str = "x_set"
    dtype: str = "float32"
    progress: bool = True
    num_threads: Optional[int] = None
    backend: str = "auto"
    trajectories: TrajectoriesConfig = field(default_factory=TrajectoriesConfig)


def register_configs() -> None:
    """Store the schema (``data_build_schema``) in Hydra's ConfigStore."""
    ConfigStore.instance().store(name="data_build_schema", node=BuildConfig)


def _need(ok: bool, key: str, allowed: str, value: Any) -> None:
    if not ok:
        raise BuildConfigError(f"{key} must be {allowed}, got {value!r}")


def _number(c: dict, key: str, lo: float, hi: float = math.inf, lo_open: bool = False, hi_open: bool = True) -> float:
    parts = key.split(".")
    v = c
    for p in parts:
        v = v[p]
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    allowed = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    _need(ok, key, f"a number {allowed}", v)
    return float(v)


def _multiple(value: float, step: float) -> Optional[int]:
    k = value / step
    return int(round(k)) if round(k) >= 1 and abs(k - round(k)) <= 1e-6 * k else None


def to_schema(cfg) -> DictConfig:
    """``cfg`` (DictConfig or dict, without ``hydra``) merged onto :class:`BuildConfig`: unknown keys
    and wrong types raise :class:`BuildConfigError` naming the key."""
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    cfg = {k: v for k, v in dict(cfg).items() if k != "hydra"}
    try:
        return OmegaConf.merge(OmegaConf.structured(BuildConfig), cfg)
    except OmegaConfBaseException as exc:
        key = getattr(exc, "full_key", None) or ""
        raise BuildConfigError(f"{key}: {exc.msg if hasattr(exc, 'msg') else exc}".lstrip(": ")) from exc


def validate(cfg) -> dict:
    """The build config as a plain dict (``samples_per_episode`` filled in), checked; errors name the field."""
    c = OmegaConf.to_container(to_schema(cfg), resolve=True)
    _need(c["out"] not in (None, "", "???"), "out", "set: the database directory to write (out=DIR)", c["out"])
    _need(
        c["n_trajectories"] >= 0,
        "n_trajectories",
        "an integer >= 0 (varied trajectories besides the circle)",
        c["n_trajectories"],
    )
    _need(c["controller"] in CONTROLLERS, "controller", f"one of {CONTROLLERS}", c["controller"])
    for key in ("duration", "control_dt", "sample_dt"):
        _number(c, key, 0.0, lo_open=True)
    _number(c, "sensor_noise", 0.0)
    _need(
        _multiple(c["sample_dt"], c["control_dt"]) is not None,
        "sample_dt",
        f"an integer multiple of control_dt ({c['control_dt']})",
        c["sample_dt"],
    )
    steps = _multiple(c["duration"], c["sample_dt"])
    _need(steps is not None, "duration", f"a positive integer multiple of sample_dt ({c['sample_dt']})", c["duration"])
    if c["samples_per_episode"] is None:
        c["samples_per_episode"] = steps
    sample_keys.check_samples_per_episode(c["samples_per_episode"], steps + 1)
    _need(
        c["num_threads"] is None or c["num_threads"] >= 1,
        "num_threads",
        "null (torch's default) or an integer >= 1",
        c["num_threads"],
    )
    _need(c["substeps"] >= 1, "substeps", "an integer >= 1", c["substeps"])
    _need(c.get("backend", "auto") in BACKENDS, "backend", f"one of {BACKENDS}", c.get("backend"))
    _need(c["integrator"] in INTEGRATORS, "integrator", f"one of {INTEGRATORS}", c["integrator"])
    _need(c["dtype"] in DTYPES, "dtype", f"one of {DTYPES}", c["dtype"])
    _need(
        c["action_key"] in sample_keys.ACTION_KEYS, "action_key", f"one of {sample_keys.ACTION_KEYS}", c["action_key"]
    )
    _number(c, "setpoint.noise", 0.0)
    _number(c, "setpoint.correlation", 0.0, 1.0)
    _number(c, "setpoint.fraction", 0.0, 1.0, hi_open=False)
    _need(c["setpoint"]["hold"] in SETPOINT_HOLDS, "setpoint.hold", f"one of {SETPOINT_HOLDS}", c["setpoint"]["hold"])
    fl = c["failures"]
    _need(fl["policy"] in FAILURE_POLICIES, "failures.policy", f"one of {FAILURE_POLICIES}", fl["policy"])
    if fl["max_tip_error"] is not None:
        _number(c, "failures.max_tip_error", 0.0, lo_open=True)
    _need(c["arm"]["kinematics"] in KINEMATICS, "arm.kinematics", f"one of {KINEMATICS}", c["arm"]["kinematics"])
    for key, check in (("arm", lambda v: SnakeParams(**v)), ("trajectories", TrajectorySetConfig.from_dict)):
        try:
            check(c[key])
        except ValueError as exc:
            raise BuildConfigError(f"{key}: {exc}") from exc
    plant_config(c)
    return c


def plant_config(c: dict) -> PlantConfig:
    """The :class:`PlantConfig` of a (validated) build config; range errors name ``plant.<field>``."""
    p = dict(c["plant"])
    try:
        return PlantConfig(**p).validate("plant.")
    except ValueError as exc:
        msg = str(exc)
        raise BuildConfigError(msg if msg.startswith("plant.") else f"plant.{msg}") from exc


__all__ = [
    "BuildConfig",
    "ArmConfig",
    "SetpointConfig",
    "FailuresConfig",
    "TrajectoriesConfig",
    "BuildConfigError",
    "validate",
    "to_schema",
    "plant_config",
    "register_configs",
    "CONTROLLERS",
    "DTYPES",
    "FAILURE_POLICIES",
]
