"""Differential inverse kinematics of the tip of the redundant 2n-DOF snake chain (batched torch).

Damped least squares (DLS) with a null-space term, using ``SnakeDynamics.tip_position`` and
``SnakeDynamics.tip_jacobian`` (J, shape (..., 3, 2n)):

    e       = x_target - tip(q)                                   (tip error, metres)
    J#      = J^T (J J^T + lambda^2 I_3)^-1                        (damped pseudo-inverse)
    N       = I - J^T (J J^T + eps I_3)^-1 J                       (null-space projector, eps tiny)
    dq      = J# e + N k (q_rest - q)                              (one iteration)
    q      <- clamp(q + dq, lower, upper)                          (optional joint limits)

``dq`` is scaled down so that no coordinate moves more than ``max_step`` radians per iteration.
Without the null-space term (k = 0) the iteration is plain DLS; with it, the posture drifts
towards ``q_rest`` inside the set of postures that put the tip at the target.

:class:`ReferenceTracker` turns a task-space reference (x, xd) into joint references
sample by sample: it predicts q_k = q_{k-1} + dt qd_{k-1} from the previous solution, then runs
``iters`` DLS iterations on the tip target x_k; the velocity reference is
``qd_ref = J# xd + null_rate N (q_rest - q_ref)`` (tip velocity plus a null-space pull towards the
rest posture) and the acceleration reference is the backward difference
``(qd_ref_k - qd_ref_{k-1}) / dt`` (zero at the first sample).
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import torch

#: DLS damping lambda (metres); lambda^2 is added to J J^T.
DEFAULT_DAMPING = 1e-2
#: Largest change of any coordinate in one DLS iteration (radians).
DEFAULT_MAX_STEP = 0.2
#: Regulariser of the null-space projector (m^2): small enough to keep N a projector, large enough for singular J.
NULL_EPS = 1e-9
#: Tip tolerance (metres) of :func:`solve_ik`.
DEFAULT_TOL = 1e-6
#: Iteration cap of :func:`solve_ik`.
DEFAULT_MAX_ITERS = 200
#: DLS iterations per sample in :class:`ReferenceTracker`.
DEFAULT_TRACK_ITERS = 1
#: Null-space rate towards the rest posture in :class:`ReferenceTracker` (1/s).
DEFAULT_NULL_RATE = 0.5


class IKResult(NamedTuple):
    q: torch.Tensor  # (..., 2n) solution
    error: torch.Tensor  # (...,) final tip error norm, metres
    iters: int  # iterations run
    converged: torch.Tensor  # (...,) bool, error <= tol


def _limits(joint_limits, q: torch.Tensor):
    if joint_limits is None:
        return None
    lo, hi = joint_limits
    lo = torch.as_tensor(lo, dtype=q.dtype, device=q.device).expand_as(q)
    hi = torch.as_tensor(hi, dtype=q.dtype, device=q.device).expand_as(q)
    if bool((lo > hi).any()):
        raise ValueError("joint_limits: every lower limit must be <= its upper limit")
    return lo, hi


def damped_pinv(J: torch.Tensor, damping: float = DEFAULT_DAMPING) -> torch.Tensor:
    """J^T (J J^T + damping^2 I)^-1, shape (..., 2n, 3)."""
    eye = torch.eye(J.shape[-2], dtype=J.dtype, device=J.device)
    JJt = J @ J.transpose(-1, -2) + (damping * damping) * eye
    return torch.linalg.solve(JJt, J).transpose(-1, -2)


def null_projector(J: torch.Tensor, eps: float = NULL_EPS) -> torch.Tensor:
    """I - J^T (J J^T + eps I)^-1 J, shape (..., 2n, 2n): moves the posture without moving the tip (to first order)."""
    n = J.shape[-1]
    eye3 = torch.eye(J.shape[-2], dtype=J.dtype, device=J.device)
    P = J.transpose(-1, -2) @ torch.linalg.solve(J @ J.transpose(-1, -2) + eps * eye3, J)
    return torch.eye(n, dtype=J.dtype, device=J.device) - P


def _limit_step(dq: torch.Tensor, max_step: float) -> torch.Tensor:
    peak = dq.abs().amax(-1, keepdim=True)
    return dq * torch.clamp(max_step / peak.clamp_min(1e-300), max=1.0)


def dls_step(
    dyn,
    q: torch.Tensor,
    x_target: torch.Tensor,
    damping: float = DEFAULT_DAMPING,
    null_gain: float = 0.0,
    q_rest: Optional[torch.Tensor] = None,
    joint_limits=None,
    max_step: float = DEFAULT_MAX_STEP,
) -> torch.Tensor:
    """One DLS iteration (module docstring) from ``q`` (..., 2n) towards ``x_target`` (..., 3); returns the new q."""
    J = dyn.tip_jacobian(q)
    e = x_target - dyn.tip_position(q)
    dq = (damped_pinv(J, damping) @ e.unsqueeze(-1)).squeeze(-1)
    if null_gain and q_rest is not None:
        dq = dq + null_gain * (null_projector(J) @ (q_rest - q).unsqueeze(-1)).squeeze(-1)
    q = q + _limit_step(dq, max_step)
    lim = _limits(joint_limits, q)
    if lim is not None:
        q = torch.maximum(torch.minimum(q, lim[1]), lim[0])
    return q


def solve_ik(
    dyn,
    x_target: torch.Tensor,
    q0: Optional[torch.Tensor] = None,
    damping: float = DEFAULT_DAMPING,
    null_gain: float = 0.0,
    q_rest: Optional[torch.Tensor] = None,
    joint_limits=None,
    tol: float = DEFAULT_TOL,
    max_iters: int = DEFAULT_MAX_ITERS,
    max_step: float = DEFAULT_MAX_STEP,
) -> IKResult:
    """Iterate :func:`dls_step` until every tip error is below ``tol`` or ``max_iters`` is reached.

    Args:
        dyn: a ``SnakeDynamics`` (its kinematic model and link lengths are used).
        x_target: (..., 3) tip targets, metres.
        q0: (..., 2n) start postures; default zeros (the arm stretched along +x).
        damping: DLS lambda (metres, > 0).
        null_gain: k of the null-space term per iteration (0 disables it), in [0, 1].
        q_rest: (..., 2n) rest posture of the null-space term.
        joint_limits: optional (lower, upper), each broadcastable to (..., 2n), radians.
        tol: tip error tolerance, metres. max_iters: iteration cap (>= 1). max_step: radians per iteration.
    """
    if not damping > 0:
        raise ValueError(f"damping must be > 0, got {damping!r}")
    if not 0.0 <= null_gain <= 1.0:
        raise ValueError(f"null_gain must be in [0, 1], got {null_gain!r}")
    if max_iters < 1:
        raise ValueError(f"max_iters must be >= 1, got {max_iters!r}")
    x_target = torch.as_tensor(x_target, dtype=dyn.dtype, device=dyn.device)
    if x_target.shape[-1:] != (3,):
        raise ValueError(f"x_target must have shape (..., 3), got {tuple(x_target.shape)}")
    if q0 is None:
        q0 = torch.zeros(*x_target.shape[:-1], dyn.n_dof, dtype=dyn.dtype, device=dyn.device)
    q = q0.clone()
    lim = _limits(joint_limits, q)
    if lim is not None:
        q = torch.maximum(torch.minimum(q, lim[1]), lim[0])
    it = 0
    for it in range(1, max_iters + 1):
        q = dls_step(dyn, q, x_target, damping, null_gain, q_rest, joint_limits, max_step)
        err = (x_target - dyn.tip_position(q)).norm(dim=-1)
        if bool((err <= tol).all()) and not null_gain:
            break
    err = (x_target - dyn.tip_position(q)).norm(dim=-1)
    return IKResult(q, err, it, err <= tol)


class ReferenceTracker:
    """Sample-by-sample joint references for a task-space reference (see the module docstring).

    Args:
        dyn: the ``SnakeDynamics`` whose kinematics define the references.
        dt: seconds between samples (> 0).
        iters: DLS iterations per sample (>= 1).
        damping: DLS lambda (metres).
        null_rate: rate of the null-space pull towards ``q_rest`` (1/s, >= 0).
        q_rest: rest posture (..., 2n); default the posture given to :meth:`reset`.
        joint_limits: optional (lower, upper) in radians.
        max_step: radians per DLS iteration.
    """

    def __init__(
        self,
        dyn,
        dt: float,
        iters: int = DEFAULT_TRACK_ITERS,
        damping: float = DEFAULT_DAMPING,
        null_rate: float = DEFAULT_NULL_RATE,
        q_rest: Optional[torch.Tensor] = None,
        joint_limits=None,
        max_step: float = DEFAULT_MAX_STEP,
    ) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if iters < 1:
            raise ValueError(f"iters must be >= 1, got {iters!r}")
        if not null_rate >= 0 or null_rate * dt > 1:
            raise ValueError(f"null_rate must be >= 0 with null_rate * dt <= 1, got {null_rate!r} (dt={dt})")
        self.dyn, self.dt, self.iters, self.damping = dyn, float(dt), int(iters), float(damping)
        self.null_rate, self.q_rest_arg, self.joint_limits, self.max_step = (
            float(null_rate),
            q_rest,
            joint_limits,
            max_step,
        )
        self.q = self.qd = self.q_rest = None

    def reset(self, q0: torch.Tensor) -> None:
        """Start from posture ``q0`` (..., 2n) (e.g. an IK solution of the first reference point)."""
        self.q = q0.clone()
        self.qd = None
        self.q_rest = (
            q0.clone()
            if self.q_rest_arg is None
            else torch.as_tensor(self.q_rest_arg, dtype=q0.dtype, device=q0.device).expand_as(q0)
        )

    def update(self, x: torch.Tensor, xd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(q_ref, qd_ref, qdd_ref), each (..., 2n), for the reference tip position ``x`` and velocity ``xd`` (..., 3)."""
        if self.q is None:
            raise RuntimeError("ReferenceTracker.update called before reset(q0)")
        dyn, q = self.dyn, self.q
        k = self.null_rate
        if self.qd is not None:  # predict with the previous velocity reference (tip motion + null-space pull)
            q = q + self.dt * self.qd
        for _ in range(self.iters):
            q = dls_step(dyn, q, x, self.damping, 0.0, None, self.joint_limits, self.max_step)
        J = dyn.tip_jacobian(q)
        qd = (damped_pinv(J, self.damping) @ xd.unsqueeze(-1)).squeeze(-1)
        if k:
            qd = qd + k * (null_projector(J) @ (self.q_rest - q).unsqueeze(-1)).squeeze(-1)
        qdd = torch.zeros_like(qd) if self.qd is None else (qd - self.qd) / self.dt
        self.q, self.qd = q, qd
        return q, qd, qdd


def joint_references(
    dyn,
    positions: torch.Tensor,
    velocities: torch.Tensor,
    dt: float,
    q0: Optional[torch.Tensor] = None,
    **tracker_kw,
) -> dict[str, torch.Tensor]:
    """Joint references for a sampled tip trajectory, tracked sample by sample.

    Args:
        dyn: ``SnakeDynamics``.
        positions, velocities: (..., T, 3) tip positions and velocities at times k * dt.
        dt: sample spacing in seconds.
        q0: start posture for the first sample's IK (default zeros); the first sample is solved
            with :func:`solve_ik` to ``DEFAULT_TOL``.
        **tracker_kw: passed to :class:`ReferenceTracker` (iters, damping, null_rate, q_rest, joint_limits).
    Returns ``{"q_ref", "qd_ref", "qdd_ref"}``, each (..., T, 2n).
    """
    positions = torch.as_tensor(positions, dtype=dyn.dtype, device=dyn.device)
    velocities = torch.as_tensor(velocities, dtype=dyn.dtype, device=dyn.device)
    if positions.shape != velocities.shape or positions.shape[-1:] != (3,) or positions.dim() < 2:
        raise ValueError(
            f"positions and velocities must both have shape (..., T, 3), got {tuple(positions.shape)}, {tuple(velocities.shape)}"
        )
    first = solve_ik(dyn, positions[..., 0, :], q0, joint_limits=tracker_kw.get("joint_limits"))
    tracker = ReferenceTracker(dyn, dt, **tracker_kw)
    tracker.reset(first.q)
    out = [tracker.update(positions[..., k, :], velocities[..., k, :]) for k in range(positions.shape[-2])]
    q, qd, qdd = (torch.stack([o[i] for o in out], -2) for i in range(3))
    return {"q_ref": q, "qd_ref": qd, "qdd_ref": qdd}


__all__ = [
    "IKResult",
    "damped_pinv",
    "null_projector",
    "dls_step",
    "solve_ik",
    "ReferenceTracker",
    "joint_references",
    "DEFAULT_DAMPING",
    "DEFAULT_TOL",
    "DEFAULT_NULL_RATE",
    "DEFAULT_TRACK_ITERS",
]
