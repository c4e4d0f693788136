"""Config of the residual log (:mod:`snake_rl.data.residual_log`): the residual MDP recorded under an excitation.

A residual log records the online residual corrector's MDP
(:class:`~snake_rl.envs.closed_loop_tracking.ClosedLoopTrackingEnv`: the observation, the offset
applied, the next measured error, the reward) at every sample of the database's robot under its
classical controller, with an *excitation policy* choosing each set-point offset instead of a
learner. :class:`ResidualLogConfig` holds every setting; its fields are checked where they are
declared (:func:`snake_rl.checks.checked`) and by its ``cross_checks`` (the excitation stays within
``offset_bound``), so a bad setting is refused naming the field (``log.excitation.amplitude``, or
``env.log_build.excitation.amplitude`` from a training config). Torch-free: a training config is
checked without torch (``tests/test_layers.py``, ``TORCH_FREE``).

Excitations (``excitation.kind``), in metres of set-point offset added to the desired tip:

* ``ar1``: per coordinate ``o_k = rho o_{k-1} + sqrt(1 - rho^2) a w_k`` (the builder's
  ``setpoint.noise``: a stationary AR(1) of std ``a`` = ``amplitude``, ``rho`` = ``correlation``);
* ``prbs``: per coordinate ``+-a``, a fresh random sign every ``period`` samples (a pseudo-random
  binary sequence on a clock of ``period`` samples);
* ``mix``: the behaviour policy (``behaviour: integrator``, the task-space integrator
  ``o_k = o_{k-1} - ki sample_dt (x_meas_k - x_des_k)`` of gain ``behaviour_ki`` held within the
  bound, as :func:`snake_rl.evaluation.tracking.integral_setpoint`) plus the ``noise`` excitation
  (``ar1`` or ``prbs``) of ``amplitude``.

The applied offset is always clipped to ``[-offset_bound, offset_bound]^3`` (the env's action box).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, List, Mapping, Optional

from snake_rl.checks import check_fields, checked, int_list, need, one_of, positive_int, positive_real, real
from snake_rl.options import FLOAT_DTYPE_NAMES

FORMAT = "snake_rl.residual_log"
FORMAT_VERSION = 1
#: ``excitation.kind``.
EXCITATIONS = ("ar1", "prbs", "mix")
#: ``excitation.noise`` (the excitation ``mix`` adds to its behaviour policy).
MIX_NOISES = ("ar1", "prbs")
#: ``excitation.behaviour``.
BEHAVIOURS = ("integrator",)
#: The robot-time budgets (minutes) of the documented logs; the last is the online corrector's.
BUDGETS_MINUTES = (10.0, 30.0, 85.0)
#: Env fields a residual log shares with the closed-loop env it feeds (``env.<name>`` = ``log.<name>``).
MDP_FIELDS = (
    "samples_per_episode",
    "sample_dt",
    "lookahead",
    "feature_scale",
    "offset_bound",
    "reward",
    "start",
    "n_trajectories",
    "trajectory_seed",
)
#: The MDP fields that say how the simulator draws a log's episodes (absent from an imported log).
POOL_FIELDS = ("start", "n_trajectories", "trajectory_seed")


@dataclass
class ExcitationConfig:
    """The excitation policy (module docstring); ``amplitude`` in metres, ``behaviour_ki`` in 1/s."""

    kind: str = checked("mix", one_of(EXCITATIONS))
    amplitude: float = checked(0.01, positive_real())
    correlation: float = checked(0.9, real(0.0, 1.0, hi_open=True))
    period: int = checked(10, positive_int())
    noise: str = checked("ar1", one_of(MIX_NOISES))
    behaviour: str = checked("integrator", one_of(BEHAVIOURS))
    behaviour_ki: float = checked(1.0, positive_real())


@dataclass
class ResidualLogConfig:
    """A residual log's settings (``python -m snake_rl.data.build_residual database=DB out=DIR key=value ...``).

    Fields:
        database: the trajectory database whose robot (``plant`` + ``plant_seed``) and controller run.
        out: the log directory to write; overwrite: replace an existing log (atomically).
        budget_minutes: robot time of the log (minutes of closed-loop operation, > 0): whole
            episodes of ``samples_per_episode`` x ``sample_dt`` s, rounded up.
        num_envs: rows simulated side by side (one episode each per batch).
        samples_per_episode ... trajectory_seed: the MDP (:data:`MDP_FIELDS`, the closed-loop env's
            fields of the same names, ``conf/env/closed_loop_tracking.yaml``).
        seed: of the excitation's random draws and the env's (trajectory picks, starts, tracker noise).
        excitation: :class:`ExcitationConfig`. dtype: stored float dtype. progress: a tqdm bar.
    """

    database: Optional[str] = None
    out: Optional[str] = None
    overwrite: bool = False
    budget_minutes: float = checked(85.0, positive_real())
    num_envs: int = checked(64, positive_int())
    samples_per_episode: int = checked(100, positive_int())
    sample_dt: float = checked(0.1, positive_real())
    lookahead: List[int] = checked(default_factory=lambda: [1, 5, 10], rule=int_list())
    feature_scale: float = checked(0.01, positive_real())
    offset_bound: float = checked(0.03, positive_real())
    reward: str = checked("x_meas", one_of(("x_meas", "x_tip")))
    start: str = checked("random", one_of(("random", "zero")))
    n_trajectories: int = checked(32, positive_int())
    trajectory_seed: int = checked(1, real(-math.inf, math.inf))
    seed: int = checked(0, real(-math.inf, math.inf))
    dtype: str = checked("float32", one_of(FLOAT_DTYPE_NAMES))
    progress: bool = True
    excitation: ExcitationConfig = field(default_factory=ExcitationConfig)

    def cross_checks(self, prefix: str) -> None:
        dot = f"{prefix}." if prefix else ""
        ex = _get(self, "excitation")
        check_fields(ex, f"{dot}excitation", ExcitationConfig)
        bound = float(_get(self, "offset_bound"))
        amp = float(_get(ex, "amplitude"))
        need(
            amp <= bound,
            f"{dot}excitation.amplitude",
            f"a number in (0, {bound:g}] m (the excitation stays within {dot}offset_bound)",
            amp,
        )


def _get(node: Any, name: str) -> Any:
    return node[name] if isinstance(node, Mapping) else getattr(node, name)


def _plain(node: Any) -> Any:
    if is_dataclass(node):
        return asdict(node)
    if isinstance(node, Mapping):
        return {k: _plain(v) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [_plain(v) for v in node]
    return node


def log_config(overrides: Optional[Mapping] = None, prefix: str = "log") -> dict:
    """The residual log config with ``overrides`` (a nested mapping; keys as the fields, nested
    ``excitation``; dotted ``"excitation.kind"`` keys work too) as a plain dict, checked: an unknown
    key or a bad value raises :class:`ConfigError` naming ``PREFIX.FIELD``."""
    base = _plain(ResidualLogConfig())
    names = {f.name for f in fields(ResidualLogConfig)}
    ex_names = {f.name for f in fields(ExcitationConfig)}
    for key, value in dict(overrides or {}).items():
        key = str(key)
        head, _, rest = key.partition(".")
        if head == "excitation" and rest:
            need(rest in ex_names, f"{prefix}.{key}", f"a field of the excitation ({sorted(ex_names)})", value)
            base["excitation"][rest] = _plain(value)
        elif head == "excitation" and isinstance(value, Mapping):
            for k, v in value.items():
                need(k in ex_names, f"{prefix}.excitation.{k}", f"a field of the excitation ({sorted(ex_names)})", v)
                base["excitation"][k] = _plain(v)
        else:
            need(key in names, f"{prefix}.{key}", f"a field of the residual log ({sorted(names)})", value)
            base[key] = _plain(value)
    for key in ("num_envs", "samples_per_episode", "n_trajectories", "trajectory_seed", "seed"):
        v = base[key]
        if isinstance(v, float) and v.is_integer():
            base[key] = int(v)
    check_fields(base, prefix, ResidualLogConfig)
    for key in ("trajectory_seed", "seed"):
        need(isinstance(base[key], int) and not isinstance(base[key], bool), f"{prefix}.{key}", "an integer", base[key])
    return base


def n_episodes(cfg: Mapping) -> int:
    """Episodes of a log: ``budget_minutes`` of robot time in whole episodes, rounded up."""
    episode_s = int(cfg["samples_per_episode"]) * float(cfg["sample_dt"])
    return max(1, math.ceil(float(cfg["budget_minutes"]) * 60.0 / episode_s - 1e-9))


def log_hash(cfg: Mapping) -> str:
    """The first 10 hex digits of the SHA-1 of a log config's simulation settings (``database``,
    ``out``, ``overwrite`` and ``progress`` left out), as sorted JSON."""
    keep = {k: v for k, v in dict(cfg).items() if k not in ("database", "out", "overwrite", "progress")}
    return hashlib.sha1(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:10]


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "EXCITATIONS",
    "MIX_NOISES",
    "BEHAVIOURS",
    "BUDGETS_MINUTES",
    "MDP_FIELDS",
    "POOL_FIELDS",
    "ExcitationConfig",
    "ResidualLogConfig",
    "log_config",
    "n_episodes",
    "log_hash",
]
