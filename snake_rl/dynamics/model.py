"""Batched Lagrangian dynamics of the point-mass snake chain (``docs/snake-model.md``).

    H(q) qdd + C(q, qd) qd + G(q) = tau - D qd

Everything is plain batched torch, no autograd: one forward pass over the links gives
the joint positions, the centre-of-mass Jacobians J_i (built as running sums of
``axis x lever`` columns) and the centre-of-mass accelerations at qdd = 0 (the
velocity-product terms, computed with the usual angular velocity / acceleration recursion).
Then

    H    = sum_i m_i J_i^T J_i + diag(armature)
    bias = sum_i J_i^T m_i (a_i(q, qd, qdd=0) + g e_y)      = C qd + G
    G    = sum_i J_i^T m_i g e_y

which is the recursive Newton-Euler result for point masses. Cost per state grows as n^3
for H (a 2n x 2n sum over n links) and n^2 for the bias; the paper model's forward dynamics
uses a batched Cholesky solve.

The rigid model's :meth:`SnakeDynamics.forward_dynamics` and :meth:`SnakeDynamics.step` use the
O(n) articulated-body algorithm of :mod:`snake_rl.dynamics.aba` instead, through
:mod:`snake_rl.dynamics.fast` (per-coordinate layout kept through the whole integrator step;
with ``compile=True`` one ``torch.compile`` graph per RK4 stage, falling back to eager, with a
warning, if compilation fails).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple, Optional

import numpy as np
import torch

from snake_rl.dynamics import numba_arm, numpy_arm
from snake_rl.dynamics.fast import RigidFastPath
from snake_rl.dynamics.params import ALGORITHMS, INTEGRATORS, SnakeParams
from snake_rl.dynamics.rows import run_blocks


class ChainState(NamedTuple):
    joints: torch.Tensor  # (..., n+1, 3) joint positions, base first, tip last
    com: torch.Tensor  # (..., n, 3) centres of mass
    jac: torch.Tensor  # (..., n, 3, 2n) d com_i / d q
    acc: Optional[torch.Tensor]  # (..., n, 3) com accelerations with qdd = 0 (None without qd)
    tip_jac: Optional[torch.Tensor]  # (..., 3, 2n) d tip / d q


def _rot_y(c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([torch.stack([c, z, s], -1), torch.stack([z, o, z], -1), torch.stack([-s, z, c], -1)], -2)


def _rot_z(c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1), torch.stack([z, z, o], -1)], -2)


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.linalg.cross(a, b, dim=-1)


class SnakeDynamics:
    """Batched dynamics of an N-link snake; any leading batch shape, float32/64, CPU/CUDA.

    Args:
        params: the chain's :class:`SnakeParams`.
        dtype, device: of every tensor this object makes.
        integrator: ``"rk4"`` or ``"semi_implicit_euler"``, used by :meth:`step`.
        substeps: integrator steps per :meth:`step` call (>= 1).
        compile: run the rigid model's articulated-body forward dynamics through
            ``torch.compile`` (fast steady state, but the first call of each dtype / batch
            layout compiles for seconds to minutes; inductor caches the result on disk).
            Falls back to eager with a warning if compilation fails. No effect on ``"paper"``.
            On a machine with more runnable processes than cores the compiled kernels'
            OpenMP barriers made it slower than eager (``docs/benchmarks.md``): off by default.
        algorithm: forward dynamics of :meth:`forward_dynamics` and :meth:`step`:
            ``"aba"`` (O(n) articulated-body recursion, rigid model only: many small ops, best
            for large batches), ``"cholesky"`` (H and the bias from the Jacobian recursion, then a
            batched Cholesky solve: fewer ops, best for small batches), or ``"auto"`` (ABA for
            the rigid model when the batch holds at least ``aba_min_batch`` states or when
            ``compile=True``, else Cholesky), or ``"closed_form"`` (opt-in, :meth:`step` only, 2 links, no
            autograd: :mod:`snake_rl.dynamics.numpy_arm`'s loop-free float64 H / bias / LDL^T, the
            whole step in Python floats row by row for small batches, in NumPy beyond; the result
            is cast back to ``dtype``, so float32 runs get float64-accurate steps), or
            ``"compiled"`` (opt-in, rigid model, CPU: :meth:`step` runs the Numba articulated-body
            RK4 of :func:`snake_rl.dynamics.kernels.batch_integrate` in float64 row by row, the
            rows split over torch's thread count, cast back to ``dtype``; :meth:`forward_dynamics`
            stays the torch ABA; needs Numba).
        aba_min_batch: the batch size from which ``"auto"`` picks ABA (measured crossover on
            2 cores: ``python scripts/bench_algorithms.py``, see ``docs/benchmarks.md``).
    """

    def __init__(
        self,
        params: SnakeParams,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
        integrator: str = "rk4",
        substeps: int = 1,
        compile: bool = False,
        algorithm: str = "auto",
        aba_min_batch: int = 512,
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
        if isinstance(aba_min_batch, bool) or not isinstance(aba_min_batch, int) or aba_min_batch < 0:
            raise ValueError(f"aba_min_batch must be an integer >= 0, got {aba_min_batch!r}")
        if algorithm in ("aba", "compiled") and params.kinematics != "rigid":
            raise ValueError(f'algorithm="{algorithm}" needs kinematics="rigid" (the paper model is no rigid chain)')
        if algorithm == "closed_form" and params.n_links != numpy_arm.N_LINKS:
            raise ValueError(f'algorithm="closed_form" needs n_links={numpy_arm.N_LINKS}, got {params.n_links}')
        self.algorithm = algorithm
        self.aba_min_batch = aba_min_batch
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.params = params
        self.n_links = params.n_links
        self.n_dof = 2 * params.n_links
        self.dtype = dtype
        self.device = torch.device(device)
        self.integrator = integrator
        self.substeps = substeps
        kw = dict(dtype=dtype, device=self.device)
        # (n,) by default; (..., n) after :meth:`scaled` (per-env model uncertainty).
        self.lengths = torch.tensor(params.lengths, **kw)
        self.masses = torch.tensor(params.masses, **kw)
        self.armature = torch.tensor(params.armatures, **kw)
        self.damping = torch.tensor(params.dampings, **kw)
        self.g = float(params.gravity)
        if not isinstance(compile, bool):
            raise ValueError(f"compile must be a bool, got {compile!r}")
        self.compile = compile
        self._fast = RigidFastPath(compile=compile)  # shared by scaled() copies, with its compiled graph

    def _closed_form_step(self, q, qd, tau, batch, h):
        """:meth:`step` through :func:`snake_rl.dynamics.numpy_arm.batch_step` (float64, CPU)."""
        rows = lambda x: (
            x.detach().expand(*batch, x.shape[-1]).reshape(-1, x.shape[-1]).to("cpu", torch.float64).numpy()
        )  # noqa: E731
        per_row = lambda x: None if x.dim() == 1 else rows(x)  # noqa: E731
        q1, qd1 = numpy_arm.batch_step(
            self.params,
            rows(q),
            rows(qd),
            rows(tau),
            h,
            self.substeps,
            self.integrator,
            lengths=per_row(self.lengths),
            masses=per_row(self.masses),
            row_step=numba_arm.stepper(self.params.kinematics) if numba_arm.active() else None,
        )
        out = lambda x: torch.from_numpy(x).reshape(*batch, self.n_dof).to(self.device, q.dtype)  # noqa: E731
        return out(q1), out(qd1)

    def _compiled_step(self, q, qd, tau, batch, h):
        """:meth:`step` through the Numba kernel (float64, CPU), rows split over torch's threads."""
        if self.device.type != "cpu":
            raise ValueError('algorithm="compiled" runs on the CPU; use "aba" or "auto" on CUDA')
        try:
            from snake_rl.dynamics import kernels
        except ImportError as exc:  # numba is optional
            raise RuntimeError('algorithm="compiled" needs numba: pip install "snake_rl[fast]"') from exc
        nd, n = self.n_dof, self.n_links
        f64 = lambda x, k: np.ascontiguousarray(  # noqa: E731
            x.detach().to("cpu", torch.float64).expand(*batch, k).reshape(-1, k).numpy()
        )
        qn, qdn = f64(q, nd).copy(), f64(qd, nd).copy()
        tn, L, m = f64(tau, nd), f64(self.lengths, n), f64(self.masses, n)
        arm, damp = f64(self.armature, nd), f64(self.damping, nd)
        rk4, g, sub = self.integrator == "rk4", self.g, self.substeps

        def rows(r):
            kernels.batch_integrate(qn[r], qdn[r], tn[r], L[r], m[r], arm[r], damp[r], g, h, sub, rk4)

        run_blocks(rows, qn.shape[0])
        out = lambda x: torch.from_numpy(x).reshape(*batch, nd).to(self.device, q.dtype)  # noqa: E731
        return out(qn), out(qdn)

    def _use_aba(self, batch: torch.Size) -> bool:
        if self.params.kinematics != "rigid" or self.algorithm in ("cholesky", "closed_form"):
            return False
        return self.algorithm in ("aba", "compiled") or self.compile or math.prod(batch) >= self.aba_min_batch

    # ------------------------------------------------------------------ parameters
    def scaled(self, length_scale: torch.Tensor | float = 1.0, mass_scale: torch.Tensor | float = 1.0) -> SnakeDynamics:
        """A copy whose link lengths and masses are multiplied by (batched) factors.

        ``length_scale`` / ``mass_scale`` broadcast against ``(..., n_links)``; a factor of
        shape ``(B, 1)`` scales every link of env b alike, ``(B, n)`` each link on its own.
        """
        new = object.__new__(SnakeDynamics)
        new.__dict__.update(self.__dict__)
        new.lengths = self.lengths * torch.as_tensor(length_scale, dtype=self.dtype, device=self.device)
        new.masses = self.masses * torch.as_tensor(mass_scale, dtype=self.dtype, device=self.device)
        return new

    # ------------------------------------------------------------------ kinematics
    def _chain(self, q: torch.Tensor, qd: Optional[torch.Tensor] = None, need_jac: bool = True) -> ChainState:
        n, nd = self.n_links, self.n_dof
        batch = q.shape[:-1]
        kw = dict(dtype=q.dtype, device=q.device)
        lengths = self.lengths.expand(*batch, n) if self.lengths.dim() == 1 else self.lengths
        lc = 0.5 * lengths
        e_y = torch.tensor([0.0, 1.0, 0.0], **kw).expand(*batch, 3)
        c, s = torch.cos(q), torch.sin(q)
        paper = self.params.kinematics == "paper"

        p = torch.zeros(*batch, 3, **kw)
        joints, coms, jacs, accs = [p], [], [], []
        jp = torch.zeros(*batch, 3, nd, **kw) if need_jac else None  # Jacobian of joint position p_l
        axes = torch.zeros(*batch, 3, nd, **kw) if need_jac else None  # S_l: axis of every coord seen by link l
        omega = torch.zeros(*batch, 3, **kw)
        alpha = torch.zeros(*batch, 3, **kw)
        ap = torch.zeros(*batch, 3, **kw)  # acceleration of p_l at qdd = 0
        R = torch.eye(3, **kw).expand(*batch, 3, 3)
        if paper:
            qa, qb = q[..., 0::2], q[..., 1::2]
            A, B = torch.cumsum(qa, -1), torch.cumsum(qb, -1)
            cA, sA, cB, sB = torch.cos(A), torch.sin(A), torch.cos(B), torch.sin(B)
            if qd is not None:
                Ad, Bd = torch.cumsum(qd[..., 0::2], -1), torch.cumsum(qd[..., 1::2], -1)
        for i in range(n):
            ia, ib = 2 * i, 2 * i + 1
            if paper:
                d = torch.stack([cA[..., i] * cB[..., i], sB[..., i], -sA[..., i] * cB[..., i]], -1)
                w_a = e_y
                w_b = torch.stack([sA[..., i], torch.zeros_like(sA[..., i]), cA[..., i]], -1)  # Ry(A_i) e_z
                if need_jac:
                    # every yaw coordinate k <= i turns link i about e_y, every pitch about u_i
                    axes = axes.clone()
                    axes[..., :, 0 : ib + 1 : 2] = w_a.unsqueeze(-1)
                    axes[..., :, 1 : ib + 1 : 2] = w_b.unsqueeze(-1)
                if qd is not None:
                    omega = Ad[..., i, None] * w_a + Bd[..., i, None] * w_b
                    # d/dt u_i = Ad_i e_y x u_i; e_y is fixed
                    alpha = (Ad[..., i] * Bd[..., i]).unsqueeze(-1) * _cross(w_a, w_b)
            else:
                w_a = R[..., :, 1]
                R = R @ _rot_y(c[..., ia], s[..., ia])
                w_b = R[..., :, 2]
                R = R @ _rot_z(c[..., ib], s[..., ib])
                d = R[..., :, 0]
                if need_jac:
                    axes = axes.clone()
                    axes[..., :, ia] = w_a
                    axes[..., :, ib] = w_b
                if qd is not None:
                    # the yaw axis is fixed in the previous link, the pitch axis in the yaw body
                    alpha = alpha + _cross(omega, w_a) * qd[..., ia, None]
                    omega = omega + w_a * qd[..., ia, None]
                    alpha = alpha + _cross(omega, w_b) * qd[..., ib, None]
                    omega = omega + w_b * qd[..., ib, None]
            r = lengths[..., i, None] * d
            rc = lc[..., i, None] * d
            com = p + rc
            coms.append(com)
            if need_jac:
                jacs.append(jp + torch.linalg.cross(axes, rc.unsqueeze(-1).expand_as(axes), dim=-2))
                jp = jp + torch.linalg.cross(axes, r.unsqueeze(-1).expand_as(axes), dim=-2)
            if qd is not None:
                accs.append(ap + _cross(alpha, rc) + _cross(omega, _cross(omega, rc)))
                ap = ap + _cross(alpha, r) + _cross(omega, _cross(omega, r))
            p = p + r
            joints.append(p)
        return ChainState(
            joints=torch.stack(joints, -2),
            com=torch.stack(coms, -2),
            jac=torch.stack(jacs, -3) if need_jac else None,
            acc=torch.stack(accs, -2) if qd is not None else None,
            tip_jac=jp,
        )

    def _masses(self, batch: torch.Size) -> torch.Tensor:
        return self.masses.expand(*batch, self.n_links) if self.masses.dim() == 1 else self.masses

    def forward_kinematics(self, q: torch.Tensor) -> torch.Tensor:
        """Joint positions ``(..., n_links + 1, 3)``: base (origin) first, tip last."""
        return self._chain(q, need_jac=False).joints

    def tip_position(self, q: torch.Tensor) -> torch.Tensor:
        """End-effector position ``(..., 3)``."""
        return self.forward_kinematics(q)[..., -1, :]

    def tip_jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """d tip / d q, ``(..., 3, 2n)``."""
        return self._chain(q).tip_jac

    # ------------------------------------------------------------------ dynamics terms
    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """H(q), ``(..., 2n, 2n)``, symmetric positive definite for armature > 0."""
        st = self._chain(q)
        return self._mass_matrix(st, q.shape[:-1])

    def _mass_matrix(self, st: ChainState, batch: torch.Size) -> torch.Tensor:
        m = self._masses(batch)
        H = torch.einsum("...l,...lik,...lij->...kj", m, st.jac, st.jac)
        return H + torch.diag_embed(self.armature.to(H.dtype).expand(*batch, self.n_dof))

    def _bias(self, st: ChainState, batch: torch.Size) -> torch.Tensor:
        m = self._masses(batch)
        f = st.acc.clone()
        f[..., 1] += self.g
        return torch.einsum("...l,...lik,...li->...k", m, st.jac, f)

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """G(q) = dV/dq, ``(..., 2n)``."""
        st = self._chain(q)
        m = self._masses(q.shape[:-1])
        return self.g * torch.einsum("...l,...lk->...k", m, st.jac[..., 1, :])

    def bias(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """C(q, qd) qd + G(q), ``(..., 2n)``; damping not included."""
        st = self._chain(q, qd)
        return self._bias(st, q.shape[:-1])

    def forward_dynamics(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """qdd = H^-1 (tau - bias - D qd), ``(..., 2n)``."""
        batch = torch.broadcast_shapes(q.shape[:-1], qd.shape[:-1], tau.shape[:-1])
        if self._use_aba(batch):
            return self._fast.forward_dynamics(self, q, qd, tau)
        return self._forward_dynamics_cholesky(q, qd, tau, batch)

    def _forward_dynamics_cholesky(self, q, qd, tau, batch):
        q, qd, tau = q.expand(*batch, -1), qd.expand(*batch, -1), tau.expand(*batch, -1)
        st = self._chain(q, qd)
        H = self._mass_matrix(st, batch)
        rhs = tau - self._bias(st, batch) - self.damping * qd
        L = torch.linalg.cholesky(H)
        return torch.cholesky_solve(rhs.unsqueeze(-1), L).squeeze(-1)

    def inverse_dynamics(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """tau = H qdd + bias + D qd, ``(..., 2n)``."""
        batch = torch.broadcast_shapes(q.shape[:-1], qd.shape[:-1], qdd.shape[:-1])
        q, qd, qdd = q.expand(*batch, -1), qd.expand(*batch, -1), qdd.expand(*batch, -1)
        st = self._chain(q, qd)
        H = self._mass_matrix(st, batch)
        return (H @ qdd.unsqueeze(-1)).squeeze(-1) + self._bias(st, batch) + self.damping * qd

    def energy(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Kinetic plus potential energy, ``(...,)``."""
        batch = torch.broadcast_shapes(q.shape[:-1], qd.shape[:-1])
        q, qd = q.expand(*batch, -1), qd.expand(*batch, -1)
        st = self._chain(q)
        H = self._mass_matrix(st, batch)
        kinetic = 0.5 * torch.einsum("...i,...ij,...j->...", qd, H, qd)
        potential = self.g * (self._masses(batch) * st.com[..., 1]).sum(-1)
        return kinetic + potential

    # ------------------------------------------------------------------ integration
    def step(
        self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor, dt: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(q, qd) after ``dt`` seconds under constant ``tau`` (integrator and substeps as configured)."""
        if not (isinstance(dt, (int, float)) and dt > 0 and dt == dt and dt != float("inf")):
            raise ValueError(f"dt must be a finite float > 0, got {dt!r}")
        h = float(dt) / self.substeps
        batch = torch.broadcast_shapes(q.shape[:-1], qd.shape[:-1], tau.shape[:-1])
        if self.algorithm == "closed_form":
            return self._closed_form_step(q, qd, tau, batch, h)
        if self.algorithm == "compiled":
            return self._compiled_step(q, qd, tau, batch, h)
        if self._use_aba(batch):
            return self._fast.step(self, q, qd, tau, h, self.substeps, self.integrator)

        def f(q, qd, tau):  # the path is chosen once per step, not at every stage
            return self._forward_dynamics_cholesky(q, qd, tau, batch)

        for _ in range(self.substeps):
            if self.integrator == "rk4":
                q, qd = self._rk4(f, q, qd, tau, h)
            else:
                qd = qd + h * f(q, qd, tau)
                q = q + h * qd
        return q, qd

    @staticmethod
    def _rk4(f, q, qd, tau, h):
        k1v, k1a = qd, f(q, qd, tau)
        k2v, k2a = qd + 0.5 * h * k1a, f(q + 0.5 * h * k1v, qd + 0.5 * h * k1a, tau)
        k3v, k3a = qd + 0.5 * h * k2a, f(q + 0.5 * h * k2v, qd + 0.5 * h * k2a, tau)
        k4v, k4a = qd + h * k3a, f(q + h * k3v, qd + h * k3a, tau)
        q = q + (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v)
        qd = qd + (h / 6.0) * (k1a + 2 * k2a + 2 * k3a + k4a)
        return q, qd


def step_isolating_failures(
    step: Callable,
    q: torch.Tensor,
    qd: torch.Tensor,
    tau: torch.Tensor,
    row_step: Optional[Callable] = None,
    errors: tuple = (torch.linalg.LinAlgError,),
) -> tuple[torch.Tensor, torch.Tensor]:
    """``step(q, qd, tau)`` of a batch; when it raises one of ``errors`` (e.g. a Cholesky failure of
    one row whose stage went non-finite), every row is stepped alone with ``row_step(i, q_i, qd_i,
    tau_i)`` (default: ``step`` on the one-row slices) and the rows that fail again come back NaN,
    so the caller flags them while the other rows run on."""
    try:
        return step(q, qd, tau)
    except errors:
        pass
    row_step = row_step or (lambda i, qi, qdi, ti: step(qi, qdi, ti))
    q_out, qd_out = torch.full_like(q, float("nan")), torch.full_like(qd, float("nan"))
    for i in range(q.shape[0]):
        try:
            qi, qdi = row_step(i, q[i : i + 1], qd[i : i + 1], tau[i : i + 1])
        except errors:
            continue
        q_out[i], qd_out[i] = qi[0], qdi[0]
    return q_out, qd_out
