"""The rigid model's fast path: articulated-body forward dynamics inside the integrators.

Two ways to run the same arithmetic (:func:`snake_rl.dynamics.aba.rigid_forward_dynamics`):

* eager: the state is kept as a list of 2n per-coordinate tensors of the batch shape through
  all integrator stages and substeps, so every op is a small elementwise op (for batches under
  torch's parallel grain size, 32768, each runs on the calling thread: no thread-pool wake-ups,
  which cost a scheduler time slice per op when the cores are shared);
* compiled (``SnakeDynamics(compile=True)``): one RK4 stage (the stage state, the articulated
  body algorithm, and the running sums of the RK4 update) is one ``torch.compile`` graph, which
  inductor turns into one fused loop over the batch; a step is four calls of it. The stage
  coefficients are passed as 0-d tensors, so one compiled graph serves every stage, integrator,
  dt and :meth:`forward_dynamics` itself. A compiler failure falls back to eager with a warning.
"""

from __future__ import annotations

import warnings
from typing import Callable, Optional, Union

import torch

from snake_rl.dynamics.aba import rigid_forward_dynamics


def rk4_stage(q, qd, tau, kq, kqd, c, acc_q, acc_qd, w, lengths, masses, armature, damping, gravity):
    """One integrator stage on ``(2n, *batch)`` tensors.

    Evaluates qdd at (q + c kq, qd + c kqd) and returns (stage velocity v, qdd, acc_q + w v,
    acc_qd + w qdd). ``c`` and ``w`` are 0-d tensors.
    """
    qs = q + c * kq
    qds = qd + c * kqd
    a = torch.stack(rigid_forward_dynamics(qs, qds, tau, lengths, masses, armature, damping, gravity), 0)
    return qds, a, acc_q + w * qds, acc_qd + w * a


class RigidFastPath:
    """Forward dynamics and integrator steps of a rigid :class:`SnakeDynamics`, eager or compiled."""

    def __init__(self, compile: bool = False) -> None:
        self.compile = compile
        self._stage: Union[None, bool, Callable] = None  # None: not built yet, False: compile failed

    # ------------------------------------------------------------------ shared
    @staticmethod
    def _model(dyn, eager: bool):
        """(lengths, masses, armature, damping, g) as the ABA takes them."""
        if not eager:
            return dyn.lengths, dyn.masses, dyn.armature, dyn.damping, dyn.g
        # Python floats where the values are shared by the batch, so that the helpers fold them
        rows = lambda x: x.tolist() if x.dim() == 1 else x.unbind(-1)  # noqa: E731
        return rows(dyn.lengths), rows(dyn.masses), dyn.armature.tolist(), dyn.damping.tolist(), dyn.g

    def _compiled_stage(self) -> Optional[Callable]:
        if not self.compile or self._stage is False:
            return None
        if self._stage is None:
            self._stage = torch.compile(rk4_stage)
        return self._stage

    def _fail(self, exc: Exception) -> None:
        warnings.warn(
            f"torch.compile of the snake dynamics failed ({exc!r}); using eager", RuntimeWarning, stacklevel=2
        )
        self._stage = False

    # ------------------------------------------------------------------ public entry points
    def forward_dynamics(self, dyn, q, qd, tau) -> torch.Tensor:
        batch = torch.broadcast_shapes(q.shape[:-1], qd.shape[:-1], tau.shape[:-1])
        stage = self._compiled_stage()
        if stage is not None:
            rows = [x.expand(*batch, x.shape[-1]).movedim(-1, 0).contiguous() for x in (q, qd, tau)]
            zero = torch.zeros((), dtype=rows[0].dtype, device=rows[0].device)
            try:
                out = stage(*rows, rows[0], rows[1], zero, rows[0], rows[1], zero, *self._model(dyn, False))
                return out[1].movedim(0, -1)
            except Exception as exc:  # any compiler failure: stay correct, eager from now on
                self._fail(exc)
        rows = [list(x.expand(*batch, x.shape[-1]).unbind(-1)) for x in (q, qd, tau)]
        return torch.stack(rigid_forward_dynamics(*rows, *self._model(dyn, True)), -1)

    def step(self, dyn, q, qd, tau, h: float, substeps: int, integrator: str):
        batch = torch.broadcast_shapes(q.shape[:-1], qd.shape[:-1], tau.shape[:-1])
        if self._compiled_stage() is not None:
            try:
                return self._step_compiled(dyn, q, qd, tau, batch, h, substeps, integrator)
            except Exception as exc:
                self._fail(exc)
        return self._step_eager(dyn, q, qd, tau, batch, h, substeps, integrator)

    # ------------------------------------------------------------------ eager: lists of rows
    def _step_eager(self, dyn, q, qd, tau, batch, h, substeps, integrator):
        model = self._model(dyn, True)
        q, qd, tau = (list(x.expand(*batch, x.shape[-1]).unbind(-1)) for x in (q, qd, tau))

        def f(q_, qd_):
            return rigid_forward_dynamics(q_, qd_, tau, *model)

        def axpy(y, x, a):
            return [torch.add(yi, xi, alpha=a) for yi, xi in zip(y, x)]

        for _ in range(substeps):
            if integrator == "rk4":
                a1 = f(q, qd)
                v2, q2 = axpy(qd, a1, 0.5 * h), axpy(q, qd, 0.5 * h)
                a2 = f(q2, v2)
                v3, q3 = axpy(qd, a2, 0.5 * h), axpy(q, v2, 0.5 * h)
                a3 = f(q3, v3)
                v4, q4 = axpy(qd, a3, h), axpy(q, v3, h)
                a4 = f(q4, v4)
                dq = [v1 + 2.0 * (x2 + x3) + x4 for v1, x2, x3, x4 in zip(qd, v2, v3, v4)]
                dqd = [x1 + 2.0 * (x2 + x3) + x4 for x1, x2, x3, x4 in zip(a1, a2, a3, a4)]
                q, qd = axpy(q, dq, h / 6.0), axpy(qd, dqd, h / 6.0)
            else:
                qd = axpy(qd, f(q, qd), h)
                q = axpy(q, qd, h)
        return torch.stack(q, -1), torch.stack(qd, -1)

    # ------------------------------------------------------------------ compiled: four fused stages
    def _step_compiled(self, dyn, q, qd, tau, batch, h, substeps, integrator):
        stage = self._compiled_stage()
        model = self._model(dyn, False)
        q, qd, tau = (x.expand(*batch, x.shape[-1]).movedim(-1, 0).contiguous() for x in (q, qd, tau))
        const = lambda v: torch.tensor(v, dtype=q.dtype, device=q.device)  # noqa: E731
        zero, half, full, w1, w2 = const(0.0), const(0.5 * h), const(h), const(h / 6.0), const(h / 3.0)
        for _ in range(substeps):
            if integrator == "rk4":
                v1, a1, acc_q, acc_qd = stage(q, qd, tau, qd, qd, zero, q, qd, w1, *model)
                v2, a2, acc_q, acc_qd = stage(q, qd, tau, v1, a1, half, acc_q, acc_qd, w2, *model)
                v3, a3, acc_q, acc_qd = stage(q, qd, tau, v2, a2, half, acc_q, acc_qd, w2, *model)
                _, _, q, qd = stage(q, qd, tau, v3, a3, full, acc_q, acc_qd, w1, *model)
            else:
                _, _, _, qd = stage(q, qd, tau, qd, qd, zero, q, qd, full, *model)
                q = q + h * qd
        return q.movedim(0, -1).contiguous(), qd.movedim(0, -1).contiguous()
