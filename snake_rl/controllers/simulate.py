"""Batched closed-loop simulation: trajectories -> IK references -> controller -> ``dyn.step``.

:func:`closed_loop` runs B trajectories at once (one per batch row). Every ``control_dt``
seconds it

1. takes the desired tip ``x_des(t)``, ``xd_des(t)`` of each row;
2. forms the controller's task-space set-point ``x_set``: ``x_des`` unless ``setpoint_fn`` is
   given; then at every sample time t_k the call ``setpoint_fn(t_k, x_meas, x_des) -> x_set``
   (all (B, 3)) decides it, and between samples the set-point is held as an offset from the
   desired path (``setpoint_hold="offset"``: x_set(t) = x_des(t) + (x_set_k - x_des(t_k)),
   xd_set = xd_des) or as a fixed point (``"value"``: x_set(t) = x_set_k, xd_set = 0);
3. turns ``x_set``, ``xd_set`` into joint references with a
   :class:`~snake_rl.kinematics.ReferenceTracker` (warm-started DLS IK with a null-space pull
   towards the start posture), so the joint references follow the set-point;
4. calls ``controller(state, reference)`` and steps the plant over ``control_dt`` with the torque
   held, plus ``tau_dist``.

The plant: without ``plant``, ``dyn`` is both the controller's world and the robot (the ideal
plant: the controller reads the true joint state, ``dyn.step`` integrates). With a
:class:`~snake_rl.controllers.plant.Plant`, ``dyn`` is the NOMINAL model (the IK, the reach check
and the start posture use it) and the robot is the plant: the controller's ``state`` holds only
its joint readings (motor-side encoders with zero offsets, quantised, delayed, finite-difference
velocity) and ``x_meas`` is its tracker's tip.

It records at every ``sample_dt`` (t_k = k sample_dt, k = 0 .. duration / sample_dt, so
``T = duration / sample_dt + 1`` samples including both ends): ``t``, ``x_des``, ``x_set``,
``x_tip`` (true tip), ``x_meas`` (the plant's tracker reading, plus Gaussian noise of std
``sensor_noise`` metres), ``q``, ``qd`` (the plant's newest joint reading and velocity: the true
state on the ideal plant), ``q_link`` (the true link angles), ``q_ref``, ``torque`` (the
controller's saturated output applied from t_k on, without the disturbance). The start state is
at rest where the joint readings equal the IK solution of each row's first point (so the tip
error starts near zero on the ideal plant) unless ``q0`` is given.
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from snake_rl.controllers.compiled import CompiledLoop, check_backend, nan_rows, resolve_backend
from snake_rl.controllers.plant import Plant
from snake_rl.kinematics import ReferenceTracker, solve_ik
from snake_rl.trajectories import DEFAULT_REACH_MARGIN, Trajectory

SETPOINT_HOLD = ("offset", "value")


def _multiple(name: str, value: float, step: float, step_name: str) -> int:
    k = value / step
    if not math.isfinite(k) or k < 1 or abs(k - round(k)) > 1e-6 * max(1.0, k):
        raise ValueError(f"{name} ({value}) must be a positive integer multiple of {step_name} ({step})")
    return int(round(k))


def sample_trajectories(trajectories, times: torch.Tensor, batch_size: Optional[int] = None):
    """Positions and velocities (B, T, 3) of one trajectory (broadcast to ``batch_size`` rows) or a list."""
    if isinstance(trajectories, Trajectory):
        X, XD = trajectories.positions(times), trajectories.velocities(times)
        if X.dim() == 2:
            B = 1 if batch_size is None else batch_size
            X, XD = X.expand(B, -1, -1), XD.expand(B, -1, -1)
        elif X.dim() != 3:
            raise ValueError(f"a batched trajectory must give (B, T, 3) positions, got {tuple(X.shape)}")
    else:
        trajectories = list(trajectories)
        if not trajectories or not all(isinstance(tr, Trajectory) for tr in trajectories):
            raise ValueError("trajectories must be a Trajectory or a non-empty sequence of Trajectory objects")
        X = torch.stack([tr.positions(times) for tr in trajectories])
        XD = torch.stack([tr.velocities(times) for tr in trajectories])
    if batch_size is not None and X.shape[0] != batch_size:
        raise ValueError(f"got {X.shape[0]} trajectories for batch_size {batch_size}")
    return X, XD


def control_torque(
    tracker: ReferenceTracker, plant: Plant, controller, x_set: torch.Tensor, xd_set: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One control period's torque and joint reference: the tracker turns the set-point ``x_set``,
    ``xd_set`` (B, 3) into joint references, the controller computes the torque from the plant's
    (delayed) readings at times ``t`` (B,). Returns ``(tau, q_ref)``; shared by :func:`closed_loop`
    and the online corrector's env."""
    q_ref, qd_ref, qdd_ref = tracker.update(x_set, xd_set)
    q_c, qd_c = plant.controller_state()
    state = {"q": q_c, "qd": qd_c, "t": t}
    reference = {"q_ref": q_ref, "qd_ref": qd_ref, "qdd_ref": qdd_ref, "x_ref": x_set, "xd_ref": xd_set}
    return controller(state, reference), q_ref


def step_plant(plant: Plant, tau: torch.Tensor, dist: torch.Tensor, when: str = "") -> None:
    """Step the plant over one control period with ``tau`` + ``dist``; a non-finite joint state raises
    ``FloatingPointError`` naming the batch rows (``when``: where in the run, for the message)."""
    try:
        plant.step(tau, dist)
    except torch.linalg.LinAlgError as exc:  # a non-finite stage state breaks the mass matrix's Cholesky
        raise FloatingPointError(f"closed loop diverged{when}: {exc}") from exc
    bad = ~(torch.isfinite(plant.q).all(-1) & torch.isfinite(plant.qd).all(-1))
    if bool(bad.any()):
        raise FloatingPointError(
            f"closed loop diverged{when}: non-finite joint state in batch rows {bad.nonzero().flatten().tolist()}"
        )


def closed_loop(
    dyn,
    controller,
    trajectories: Union[Trajectory, Sequence[Trajectory]],
    duration: float,
    control_dt: float = 0.01,
    sample_dt: float = 1.0,
    q0: Optional[torch.Tensor] = None,
    sensor_noise: float = 0.0,
    setpoint_fn: Optional[Callable] = None,
    generator: Optional[torch.Generator] = None,
    tau_dist: Union[None, torch.Tensor, Callable] = None,
    progress: bool = False,
    batch_size: Optional[int] = None,
    setpoint_hold: str = "offset",
    tracker_kw: Optional[dict] = None,
    reach_margin: Optional[float] = DEFAULT_REACH_MARGIN,
    plant: Optional[Plant] = None,
    backend: str = "auto",
) -> TensorDict:
    """Simulate B closed loops (module docstring); returns a TensorDict of batch shape (B, T).

    Args:
        dyn: the ``SnakeDynamics`` of the IK (may be ``scaled`` per row); also the robot without ``plant``.
        controller: a :class:`~snake_rl.controllers.base.Controller` with ``dt == control_dt``.
        trajectories: a Trajectory (a single one is repeated ``batch_size`` times, default 1)
            or a sequence of B of them.
        duration: seconds, a multiple of ``sample_dt``; ``sample_dt`` a multiple of ``control_dt``.
        q0: (B, 2n) or (2n,) start posture (what the joint readings say at rest); default the IK solution of
            each first point.
        sensor_noise: std of the Gaussian noise on ``x_meas`` (metres, >= 0), drawn from ``generator``.
        setpoint_fn: ``f(t, x_meas, x_des) -> x_set`` called at every sample time, or None.
        tau_dist: additive plant torque: (B, 2n) / (2n,) constant or ``f(t, q, qd) -> (B, 2n)``.
        progress: show a tqdm bar over control steps.
        setpoint_hold: ``"offset"`` or ``"value"`` (module docstring).
        tracker_kw: keyword arguments of :class:`~snake_rl.kinematics.ReferenceTracker`.
        reach_margin: check every Trajectory against ``reach_margin * reach`` first (None: skip).
        plant: the robot (:class:`~snake_rl.controllers.plant.Plant`, built on ``dyn.params``); None: ``dyn``.
        backend: ``"auto"`` (the compiled kernel where it supports the loop, the torch path otherwise,
            e.g. on CUDA), ``"compiled"`` (an error where it does not) or ``"torch"``
            (:mod:`snake_rl.controllers.compiled`). Both give the same result to round-off.
    """
    if getattr(controller, "dt", None) is None or abs(controller.dt - control_dt) > 1e-12:
        raise ValueError(f"controller.dt ({getattr(controller, 'dt', None)}) must equal control_dt ({control_dt})")
    if not sensor_noise >= 0:
        raise ValueError(f"sensor_noise must be >= 0 (metres), got {sensor_noise!r}")
    if setpoint_hold not in SETPOINT_HOLD:
        raise ValueError(f"setpoint_hold must be one of {SETPOINT_HOLD}, got {setpoint_hold!r}")
    check_backend(backend)
    every = _multiple("sample_dt", sample_dt, control_dt, "control_dt")
    n_samples = _multiple("duration", duration, sample_dt, "sample_dt")
    n_ctrl = every * n_samples
    if reach_margin is not None:
        for tr in [trajectories] if isinstance(trajectories, Trajectory) else list(trajectories):
            tr.check_reachable(dyn, margin=reach_margin, horizon=duration)
    kw = dict(dtype=dyn.dtype, device=dyn.device)
    times = torch.arange(n_ctrl + 1, **kw) * control_dt
    X, XD = sample_trajectories(trajectories, times, batch_size)
    X, XD = X.to(**kw), XD.to(**kw)
    B, nd = X.shape[0], dyn.n_dof

    if plant is None:
        plant = Plant.around(dyn)
    elif plant.n_dof != nd:
        raise ValueError(f"plant has {plant.n_dof} coordinates, the model {nd}")
    if q0 is None:
        q_read = solve_ik(dyn, X[:, 0]).q
    else:
        q_read = torch.as_tensor(q0, **kw).expand(B, nd).clone()
    plant.reset(q_read, control_dt)
    tracker = ReferenceTracker(dyn, control_dt, **(tracker_kw or {}))
    tracker.reset(q_read)
    controller.reset(B)
    d = None
    if callable(tau_dist):
        dist_fn = tau_dist
    else:
        d = torch.zeros(nd, **kw) if tau_dist is None else torch.as_tensor(tau_dist, **kw)
        d = d.expand(B, nd)
        dist_fn = lambda t, q_, qd_: d  # noqa: E731

    if resolve_backend(backend, dyn, controller, plant, tau_dist) == "compiled":
        out = _run_compiled(
            dyn, controller, plant, tracker, X, XD, times, every, n_samples, setpoint_fn, setpoint_hold,
            sensor_noise, generator, d, progress,
        )  # fmt: skip
        return TensorDict(out, batch_size=[B, n_samples + 1])
    names3 = ("x_des", "x_set", "x_tip", "x_meas")
    namesq = ("q", "qd", "q_link", "q_ref", "torque")
    rec = {k: [] for k in names3 + namesq}
    held = torch.zeros(B, 3, **kw)  # offset (or value) of the set-point
    steps = range(n_ctrl + 1)
    if progress:
        steps = tqdm(steps, desc="closed loop", unit="step")
    for k in steps:
        t = float(times[k])
        x_des, xd_des = X[:, k], XD[:, k]
        sample = k % every == 0
        if sample:
            x_tip = plant.tip_position()
            x_meas = plant.measure_tip(generator)
            if sensor_noise:
                x_meas = x_meas + sensor_noise * torch.randn(x_tip.shape, generator=generator, **kw)
            if setpoint_fn is not None:
                x_new = torch.as_tensor(setpoint_fn(t, x_meas, x_des), **kw)
                if x_new.shape != (B, 3):
                    raise ValueError(f"setpoint_fn must return a ({B}, 3) tensor, got {tuple(x_new.shape)}")
                held = x_new - x_des if setpoint_hold == "offset" else x_new
        if setpoint_fn is None:
            x_set, xd_set = x_des, xd_des
        elif setpoint_hold == "offset":
            x_set, xd_set = x_des + held, xd_des
        else:
            x_set, xd_set = held, torch.zeros_like(xd_des)
        tau, q_ref = control_torque(tracker, plant, controller, x_set, xd_set, torch.full((B,), t, **kw))
        if sample:
            q_r, qd_r = plant.reading()
            for name, val in zip(names3 + namesq, (x_des, x_set, x_tip, x_meas, q_r, qd_r, plant.q_link, q_ref, tau)):
                rec[name].append(val)
        if k < n_ctrl:
            step_plant(plant, tau, dist_fn(t, plant.q, plant.qd), f" at t = {t:.3f} s")
    out = {name: torch.stack(v, 1) for name, v in rec.items()}
    out["t"] = times[::every].expand(B, -1).clone()
    return TensorDict(out, batch_size=[B, n_samples + 1])


def _run_compiled(
    dyn, controller, plant, tracker, X, XD, times, every, n_samples, setpoint_fn, setpoint_hold, sensor_noise,
    generator, dist, progress,
) -> dict:  # fmt: skip
    """:func:`closed_loop`'s loop on the compiled kernel, one kernel call per sample period; the
    random draws (tracker noise, sensor noise, then whatever ``setpoint_fn`` draws) come from
    ``generator`` in the torch path's order, so both paths see the same noise."""
    B, nd = X.shape[0], dyn.n_dof
    loop = CompiledLoop(dyn, controller, plant, tracker, B)
    Xn, XDn = X.numpy(), XD.numpy()
    dist_n = np.ascontiguousarray(dist.detach().to(torch.float64).numpy())
    T = n_samples + 1
    rec = {k: np.empty((B, T, 3)) for k in ("x_des", "x_set", "x_tip", "x_meas")}
    rec.update({k: np.empty((B, T, nd)) for k in ("q", "qd", "q_link", "q_ref", "torque")})
    K = loop.K
    hold = K.HOLD_NONE if setpoint_fn is None else (K.HOLD_OFFSET if setpoint_hold == "offset" else K.HOLD_VALUE)
    held = np.zeros((B, 3))
    kw = dict(dtype=torch.float64)
    samples = range(T)
    if progress:
        samples = tqdm(samples, desc="closed loop", unit="sample")
    for s in samples:
        k = s * every
        t = float(times[k])
        noise = torch.randn((B, 3), generator=generator, **kw) if loop.on["tracker_noise"] else None
        extra = torch.randn((B, 3), generator=generator, **kw) if sensor_noise else None
        x_tip, x_meas = loop.measure(noise, extra, sensor_noise)
        x_des = Xn[:, k]
        if setpoint_fn is not None:
            loop.push()  # the objects' state is the sample's (setpoint functions may read plant.reading())
            x_new = torch.as_tensor(setpoint_fn(t, torch.from_numpy(x_meas), X[:, k]), **kw)
            if x_new.shape != (B, 3):
                raise ValueError(f"setpoint_fn must return a ({B}, 3) tensor, got {tuple(x_new.shape)}")
            x_new = x_new.numpy()
            held = np.ascontiguousarray(x_new - x_des if setpoint_hold == "offset" else x_new)
        x_set = x_des if hold == K.HOLD_NONE else (x_des + held if hold == K.HOLD_OFFSET else held)
        q_r, qd_r = loop.reading()
        for name, val in (("x_des", x_des), ("x_set", x_set), ("x_tip", x_tip), ("x_meas", x_meas), ("q", q_r)):
            rec[name][:, s] = val
        rec["qd"][:, s], rec["q_link"][:, s] = qd_r, loop.q_link
        last = s == T - 1
        n_per = 1 if last else every
        q_ref, tau, bad_at = loop.run(
            np.ascontiguousarray(Xn[:, k : k + n_per]), np.ascontiguousarray(XDn[:, k : k + n_per]), held, hold,
            dist_n, 0 if last else n_per,
        )  # fmt: skip
        rec["q_ref"][:, s], rec["torque"][:, s] = q_ref, tau
        j, rows = nan_rows(bad_at)
        if j >= 0:
            loop.push()
            raise FloatingPointError(
                f"closed loop diverged at t = {float(times[k + j]):.3f} s: non-finite joint state in batch rows {rows}"
            )
    loop.push()
    out = {name: torch.from_numpy(v) for name, v in rec.items()}
    out["t"] = times[::every].expand(B, -1).clone()
    return out


def tracking_errors(td: TensorDict, measured: str = "x_tip", desired: str = "x_des") -> dict[str, torch.Tensor]:
    """Per-row tip tracking errors over the samples of a :func:`closed_loop` result.

    Returns ``mean`` (mean Euclidean distance, m), ``max`` (m), ``rmse`` (m, root of the mean
    squared distance) and ``mse`` (mean over samples and the 3 coordinates of the squared
    coordinate error, m^2), each (B,).
    """
    e = td[measured] - td[desired]
    d = e.norm(dim=-1)
    return {"mean": d.mean(-1), "max": d.amax(-1), "rmse": d.pow(2).mean(-1).sqrt(), "mse": e.pow(2).mean((-1, -2))}


__all__ = ["closed_loop", "tracking_errors", "sample_trajectories", "SETPOINT_HOLD"]
