"""Closed-loop evaluation of a learned position corrector under model mismatch (beyond the paper; a library).

The corrector (the dataset-tracking DDPG actor) maps the measured tip to a corrected position; here
that position becomes the set-point of the classical controller (PID or FWA-BPNN-PID) inside
:func:`snake_rl.controllers.closed_loop` (``setpoint_fn``), and the true tip error ``|x_tip -
x_des|`` is compared with the same controller fed the desired path itself (uncorrected).

Model mismatch: the plant is ``dyn.scaled(length_scale, mass_scale)`` (e.g. masses or lengths
+-20 %) while the controller keeps the nominal model it was built with. Note that
``closed_loop``'s inverse kinematics uses the plant it simulates, so a length mismatch there
is seen by the controller's IK (a calibrated kinematic model); only the dynamic terms (the PID's
model weighting and gravity compensation) stay nominal. Every condition and trajectory runs as
one batch row of a single ``closed_loop`` call. The plant conditions (:class:`Condition`,
:data:`MISMATCH_CONDITIONS`) are the model-based evaluation's too (:mod:`snake_rl.evaluation.regulation`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import torch

from snake_rl.controllers import closed_loop
from snake_rl.evaluation.dataset import Actor, apply_actor
from snake_rl.evaluation.metrics import error_stats, tip_errors
from snake_rl.trajectories import DEFAULT_REACH_MARGIN


@dataclass(frozen=True)
class Condition:
    """A plant variant: ``name`` and the factors on every link's length and mass (> 0)."""

    name: str
    length_scale: float = 1.0
    mass_scale: float = 1.0

    def __post_init__(self) -> None:
        for key in ("length_scale", "mass_scale"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"Condition {self.name!r}: {key} must be a float > 0, got {v!r}")


#: Nominal plant and masses / lengths off by +-20 % (the model-based evaluation adds more:
#: :data:`snake_rl.evaluation.regulation.PLANT_CONDITIONS`).
MISMATCH_CONDITIONS = (
    Condition("nominal"),
    Condition("masses +20 %", mass_scale=1.2),
    Condition("masses -20 %", mass_scale=0.8),
    Condition("lengths +20 %", length_scale=1.2),
    Condition("lengths -20 %", length_scale=0.8),
)


def actor_setpoint_fn(
    actor: Actor,
    low: Optional[torch.Tensor] = None,
    high: Optional[torch.Tensor] = None,
    actor_dtype: torch.dtype = torch.float32,
) -> Callable:
    """``f(t, x_meas, x_des) -> x_set``: the greedy actor's corrected position from the measured tip."""

    def fn(t, x_meas, x_des):
        return apply_actor(actor, x_meas.to(actor_dtype), low, high).to(x_meas.dtype)

    return fn


def compare_closed_loop(
    actor: Actor,
    dyn,
    make_controller: Callable,
    trajectories: Sequence,
    duration: float,
    control_dt: float,
    sample_dt: float,
    conditions: Sequence[Condition] = MISMATCH_CONDITIONS,
    low: Optional[torch.Tensor] = None,
    high: Optional[torch.Tensor] = None,
    actor_dtype: torch.dtype = torch.float32,
    **closed_loop_kw,
) -> list[dict]:
    """Tip errors of the controller with and without the corrector, per plant condition.

    Args:
        actor: the corrector (greedy).
        dyn: the nominal ``SnakeDynamics`` (what the controller and the data were made with).
        make_controller: ``make_controller(nominal_dyn) -> Controller`` (its ``dt == control_dt``).
        trajectories: the Trajectory objects to track (e.g. held-out ones).
        duration, control_dt, sample_dt: as in :func:`snake_rl.controllers.closed_loop`; the
            corrector is queried every ``sample_dt`` (the database's sample time).
        conditions: plant variants (:class:`Condition`).
        low, high: the corrector's action box (the env's bounds).
        closed_loop_kw: further keyword arguments of ``closed_loop`` (``sensor_noise``, ``generator``, ...).

    Returns:
        one dict per condition (a condition whose plant cannot reach a trajectory, checked like
        ``closed_loop`` does with ``reach_margin``, gets only a ``skipped`` reason):
        ``condition``, ``length_scale``, ``mass_scale``, then the
        :func:`~snake_rl.evaluation.metrics.error_stats` of the uncorrected run (``pid_*``) and of
        the corrected run (``corrected_*``), pooled over trajectories and samples.
    """
    trajectories = list(trajectories)
    if not trajectories or not conditions:
        raise ValueError("compare_closed_loop needs at least one trajectory and one condition")
    margin = closed_loop_kw.pop("reach_margin", DEFAULT_REACH_MARGIN)
    skipped = {}
    if margin is not None:  # a shorter plant may not reach every trajectory: skip those conditions
        for c in conditions:
            try:
                for tr in trajectories:
                    tr.check_reachable(dyn.scaled(length_scale=c.length_scale), margin=margin, horizon=duration)
            except ValueError as exc:
                skipped[c.name] = str(exc)
    all_conditions = list(conditions)
    conditions = [c for c in conditions if c.name not in skipped]
    if not conditions:
        return [_skipped_row(c, skipped[c.name]) for c in all_conditions]
    n_tr = len(trajectories)
    kw = dict(dtype=dyn.dtype, device=dyn.device)
    ls = torch.tensor([c.length_scale for c in conditions for _ in trajectories], **kw).unsqueeze(-1)
    ms = torch.tensor([c.mass_scale for c in conditions for _ in trajectories], **kw).unsqueeze(-1)
    plant = dyn.scaled(length_scale=ls, mass_scale=ms)
    rows_tr = [tr for _ in conditions for tr in trajectories]
    runs = {}
    for name, fn in (("pid", None), ("corrected", actor_setpoint_fn(actor, low, high, actor_dtype))):
        td = closed_loop(
            plant,
            make_controller(dyn),
            rows_tr,
            duration,
            control_dt=control_dt,
            sample_dt=sample_dt,
            setpoint_fn=fn,
            reach_margin=margin,
            **closed_loop_kw,
        )
        runs[name] = tip_errors(td.get("x_tip"), td.get("x_des")).reshape(len(conditions), n_tr, -1)
    done = {}
    for i, c in enumerate(conditions):
        row = {"condition": c.name, "length_scale": c.length_scale, "mass_scale": c.mass_scale}
        for name, err in runs.items():
            row.update({f"{name}_{k}": v for k, v in error_stats(err[i]).items()})
        done[c.name] = row
    return [done[c.name] if c.name in done else _skipped_row(c, skipped[c.name]) for c in all_conditions]


def _skipped_row(c: Condition, reason: str) -> dict:
    return {"condition": c.name, "length_scale": c.length_scale, "mass_scale": c.mass_scale, "skipped": reason}


def closed_loop_table(rows: Sequence[dict]) -> str:
    """Markdown table of :func:`compare_closed_loop` rows (errors in mm, variance in 1e-5 m^2)."""
    head = "| plant | mean error, controller (mm) | mean error, corrected (mm) | change | error variance, controller (1e-5 m²) | error variance, corrected (1e-5 m²) |"
    lines = [head, "|---|---|---|---|---|---|"]
    for r in rows:
        if "skipped" in r:
            lines.append(f"| {r['condition']} | not run: a trajectory is out of this plant's reach | | | | |")
            continue
        a, b = r["pid_mean_error"], r["corrected_mean_error"]
        change = f"{100 * (b - a) / a:+.1f} %" if a > 0 else "–"
        lines.append(
            f"| {r['condition']} | {1e3 * a:.3f} | {1e3 * b:.3f} | {change} | "
            f"{r['pid_error_var'] / 1e-5:.4f} | {r['corrected_error_var'] / 1e-5:.4f} |"
        )
    return "\n".join(lines)
