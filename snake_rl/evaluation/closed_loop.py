"""Closed-loop evaluation of a learned position corrector (beyond the paper).

The corrector (the data-driven DDPG actor) maps the measured tip to a corrected position; here
that position becomes the set-point of the classical controller (PID or FWA-BPNN-PID) inside
:func:`snake_rl.controllers.closed_loop` (``setpoint_fn``), and the true tip error ``|x_tip -
x_des|`` is compared with the same controller fed the desired path itself (uncorrected).

Model mismatch: the plant is ``dyn.scaled(length_scale, mass_scale)`` (e.g. masses or lengths
+-20 %) while the controller keeps the nominal model it was built with. Note that
``closed_loop``'s inverse kinematics uses the plant it simulates, so a length mismatch there
is seen by the controller's IK (a calibrated kinematic model); only the dynamic terms (the PID's
model weighting and gravity compensation) stay nominal. Every condition and trajectory runs as
one batch row of a single ``closed_loop`` call.

On one (realistic) robot, :func:`compare_methods` runs several set-point methods side by side in
one batched closed loop: the plain controller, the calibrated one
(:mod:`snake_rl.controllers.calibration`), the learned corrector deployed on the desired path
(:func:`corrector_setpoint`: set-point = corrector(x_des), a direct inverse of the closed loop)
and their combination.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import torch

from snake_rl.controllers import closed_loop
from snake_rl.controllers.ilc import ILCConfig, SetpointILC
from snake_rl.envs.closed_loop_tracking import next_offset, online_observation
from snake_rl.envs.dataset_tracking import CorrectorSpec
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


# ---------------------------------------------------------------------- methods on one robot
#: ``f(t, x_meas, x_des, q, rows) -> x_set`` for the batch rows ``rows`` of a method (all (R, 3);
#: ``q`` the plant's newest joint reading, (R, 2n)); ``None``: the controller tracks ``x_des``.
SetpointMethod = Optional[Callable]


def corrector_setpoint(
    actor: Actor,
    spec: CorrectorSpec,
    trajectories: Sequence,
    duration: float,
    sample_dt: float,
    low: Optional[torch.Tensor] = None,
    high: Optional[torch.Tensor] = None,
    actor_dtype: torch.dtype = torch.float32,
    base: SetpointMethod = None,
) -> Callable:
    """The learned corrector deployed as a direct inverse: set-point = corrector(x_des, xd_des).

    The input is ``spec.observation(x_des, xd_des)`` with ``xd_des`` the same finite difference
    as in training (:func:`~snake_rl.envs.dataset_tracking.desired_velocity`: central over
    ``sample_dt``, one-sided at the ends) of ``trajectories[i]`` (one per row of the method);
    the corrected position is ``spec.position(x_des, action)``. ``base``: a method whose
    set-point the correction is added to (e.g. the calibrated controller's).
    """
    trajectories = list(trajectories)

    def fn(t, x_meas, x_des, q, rows):
        kw = dict(dtype=torch.float64)
        lo, hi = max(t - sample_dt, 0.0), min(t + sample_dt, duration)
        ends = torch.tensor([lo, hi], **kw)
        pos = torch.stack([trajectories[i].positions(ends) for i in range(len(rows))]).to(x_des)
        xd = (pos[:, 1] - pos[:, 0]) / (hi - lo)
        obs = spec.observation(x_des, xd).to(actor_dtype)
        x_cor = spec.position(x_des, apply_actor(actor, obs, low, high, action_dim=3).to(x_des))
        if base is None:
            return x_cor
        return base(t, x_meas, x_des, q, rows) + (x_cor - x_des)

    return fn


def online_setpoint(
    actor: Actor,
    trajectories: Sequence,
    lookahead: Sequence[int],
    sample_dt: float,
    feature_scale: float,
    offset_bound: float,
    actor_dtype: torch.dtype = torch.float32,
    base: SetpointMethod = None,
    action: str = "offset",
    increment_bound: float = 0.0,
) -> Callable:
    """The online (closed-loop residual RL) corrector as a set-point method: at every sample its
    input is :func:`~snake_rl.envs.closed_loop_tracking.online_observation` of the desired tip,
    ``trajectories[i]`` at the ``lookahead`` samples ahead, the measured tip and the offset it
    gave at the previous sample (zero at the first), exactly as in
    :class:`~snake_rl.envs.closed_loop_tracking.ClosedLoopTrackingEnv`; set-point = ``x_des`` (or
    ``base``'s set-point) + its offset (``action="increment"``: the previous offset + its action),
    clipped to ``offset_bound`` (:func:`~snake_rl.envs.closed_loop_tracking.next_offset`)."""
    trajectories = list(trajectories)
    ahead_dt = torch.tensor([int(h) for h in lookahead], dtype=torch.float64) * float(sample_dt)
    prev: dict = {}

    def fn(t, x_meas, x_des, q, rows):
        ahead = torch.stack([trajectories[i].positions(t + ahead_dt) for i in range(len(rows))]).to(x_des)
        offset = prev.get("offset", torch.zeros_like(x_des))
        obs = online_observation(x_des, ahead, x_meas, offset, feature_scale, offset_bound).to(actor_dtype)
        a = apply_actor(actor, obs, action_dim=3).to(x_des)
        a = next_offset(a, offset, action, offset_bound, increment_bound)
        prev["offset"] = a
        return (x_des if base is None else base(t, x_meas, x_des, q, rows)) + a

    return fn


def integral_setpoint(ki: float, sample_dt: float, offset_bound: Optional[float] = None) -> Callable:
    """The classical outer loop on the measured tip: ``x_set = x_des + ki * integral(x_des - x_meas) dt``
    (the integral summed at every sample, ``ki`` in 1/s), the offset clipped to ``offset_bound``
    with the integral held there (anti-windup), the same bound as the online corrector's action."""
    state: dict = {}

    def fn(t, x_meas, x_des, q, rows):
        integral = state.get("integral", torch.zeros_like(x_des)) + (x_des - x_meas) * float(sample_dt)
        if offset_bound is not None and ki > 0:
            lim = float(offset_bound) / float(ki)
            integral = integral.clamp(-lim, lim)
        state["integral"] = integral
        return x_des + float(ki) * integral

    return fn


def calibrated_setpoint(model) -> Callable:
    """The calibrated controller (:class:`~snake_rl.controllers.calibration.CalibratedModel`):
    the nominal IK gets ``x_des - d(q)`` at the current reading."""
    return lambda t, x_meas, x_des, q, rows: model.setpoint(x_des, q)


def compare_methods(
    methods: dict,
    dyn,
    plant,
    make_controller: Callable,
    trajectories: Sequence,
    duration: float,
    control_dt: float,
    sample_dt: float,
    names: Optional[Sequence[str]] = None,
    durations: Optional[Sequence[float]] = None,
    **closed_loop_kw,
) -> dict:
    """Every method on every trajectory in ONE batched closed loop on ``plant``, rows method-major.

    Args:
        methods: ``{name: SetpointMethod}`` (e.g. ``{"pid": None, "corrector": corrector_setpoint(...)}``).
        dyn: the nominal model (the controller's, the IK's).
        plant: ``plant(n_rows) -> Plant``, the robot for ``n_rows`` batch rows.
        make_controller: ``make_controller(dyn) -> Controller``.
        trajectories, duration, control_dt, sample_dt: as in :func:`~snake_rl.controllers.closed_loop`.
        names: a name per trajectory (default ``traj<i>``); equal names are pooled into one entry
            (e.g. one trajectory under several tracker-noise draws).
        durations: seconds per trajectory (<= ``duration``): its statistics use the samples up to it.

    Returns:
        ``{"trajectories": [{"name", "methods": {method: stats}}], "methods": {method: pooled stats}}``
        with stats ``mean_error``, ``rms_error``, ``max_error`` (true tip against the desired path,
        m, over the samples) and ``effort`` (RMS joint torque over samples and joints, N m).
    """
    trajectories = list(trajectories)
    if not trajectories or not methods:
        raise ValueError("compare_methods needs at least one trajectory and one method")
    names = list(names or [f"traj{i}" for i in range(len(trajectories))])
    n_tr, order = len(trajectories), list(methods)
    robot = plant(len(order) * n_tr)
    blocks = {m: list(range(i * n_tr, (i + 1) * n_tr)) for i, m in enumerate(order)}

    def setpoint(t, x_meas, x_des):
        x_set = x_des.clone()
        q = robot.reading()[0]
        for m, rows_ in blocks.items():
            if methods[m] is not None:
                idx = torch.tensor(rows_)
                x_set[idx] = methods[m](t, x_meas[idx], x_des[idx], q[idx], rows_).to(x_set)
        return x_set

    rows_tr = [tr for _ in order for tr in trajectories]
    td = closed_loop(
        dyn,
        make_controller(dyn),
        rows_tr,
        duration,
        control_dt=control_dt,
        sample_dt=sample_dt,
        setpoint_fn=setpoint,
        plant=robot,
        **closed_loop_kw,
    )
    err = tip_errors(td.get("x_tip"), td.get("x_des"))  # (B, T)
    tau = td.get("torque")
    ends = torch.tensor(list(durations or [duration] * n_tr), dtype=torch.float64).repeat(len(order))
    keep = td.get("t").to(torch.float64) <= ends.unsqueeze(-1) + 1e-9  # (B, T)

    def stats(rows_):
        k = keep[rows_]
        e, u = err[rows_][k], tau[rows_][k]
        return {
            "mean_error": float(e.mean()),
            "rms_error": float(e.pow(2).mean().sqrt()),
            "max_error": float(e.max()),
            "effort": float(u.pow(2).mean().sqrt()),
        }

    groups = {n: [j for j in range(n_tr) if names[j] == n] for n in dict.fromkeys(names)}
    per = [{"name": n, "methods": {m: stats([blocks[m][j] for j in js]) for m in order}} for n, js in groups.items()]
    return {"trajectories": per, "methods": {m: stats(blocks[m]) for m in order}}


def methods_table(result: dict, baseline: str = "pid") -> str:
    """Markdown table of :func:`compare_methods`: mean / RMS / max tip error (mm), effort (N m), ratio to ``baseline``."""
    order = list(result["methods"])
    head = "| trajectory | method | mean (mm) | RMS (mm) | max (mm) | effort (N m) | mean / " + baseline + " |"
    lines = [head, "|---|---|---:|---:|---:|---:|---:|"]
    for entry in result["trajectories"] + [{"name": "**all**", "methods": result["methods"]}]:
        ref = entry["methods"].get(baseline, {}).get("mean_error")
        for m in order:
            s = entry["methods"][m]
            ratio = f"{s['mean_error'] / ref:.3f}" if ref else "–"
            lines.append(
                f"| {entry['name']} | {m} | {1e3 * s['mean_error']:.3f} | {1e3 * s['rms_error']:.3f} | "
                f"{1e3 * s['max_error']:.3f} | {s['effort']:.3f} | {ratio} |"
            )
    return "\n".join(lines)


def run_ilc(
    dyn,
    plant,
    make_controller: Callable,
    trajectories: Sequence,
    duration: float,
    control_dt: float,
    sample_dt: float,
    config=None,
    **closed_loop_kw,
) -> list[dict]:
    """Iterative learning control (:class:`~snake_rl.controllers.ilc.SetpointILC`) on repeated trials of
    ``trajectories`` (one batch row each, all in one closed loop per trial) on a fresh ``plant(n_rows)``
    per trial. Returns per trial (the first is the plain controller) the pooled true-tip ``mean_error``,
    ``rms_error``, ``max_error`` (m) and ``effort`` (N m)."""
    trajectories = list(trajectories)
    n_samples = int(round(duration / sample_dt)) + 1
    ilc = SetpointILC(len(trajectories), n_samples, sample_dt, config or ILCConfig())
    out = []
    for _ in range(ilc.config.iterations + 1):
        robot = plant(len(trajectories))
        td = closed_loop(
            dyn,
            make_controller(dyn),
            trajectories,
            duration,
            control_dt=control_dt,
            sample_dt=sample_dt,
            setpoint_fn=ilc,
            plant=robot,
            **closed_loop_kw,
        )
        e, u = tip_errors(td.get("x_tip"), td.get("x_des")), td.get("torque")
        out.append(
            {
                "mean_error": float(e.mean()),
                "rms_error": float(e.pow(2).mean().sqrt()),
                "max_error": float(e.max()),
                "effort": float(u.pow(2).mean().sqrt()),
            }
        )
        ilc.update(td.get("x_meas").to(torch.float64), td.get("x_des").to(torch.float64))
    return out
