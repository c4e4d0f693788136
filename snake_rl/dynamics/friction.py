"""Coulomb (dry) joint friction as a velocity-level impulse, without stiffening the integrator.

A dry-friction torque ``-c sign(qd)`` is discontinuous at qd = 0; put inside an explicit
integrator on this arm's light distal joints (about 1e-3 kg m^2) it chatters unless the step is
tiny. As physics engines do, it is applied instead once per step as an impulse ``p`` bounded by
``|p_j| <= c_j h`` that removes as much of the joint velocity as it can:

    v = v_free + M^-1 p,      p = argmin 1/2 p^T M^-1 p + p^T v_free   s.t.  |p_j| <= c_j h

(the maximal-dissipation principle: a joint whose friction bound is not reached ends the step at
rest, "sticks"; the others slide with ``p_j = -c_j h sign(v_j)``). The box-constrained quadratic
program is solved by projected Gauss-Seidel, warm-started from the previous step's impulse.
"""

from __future__ import annotations

from typing import Optional

import torch


def friction_impulse(
    v_free: torch.Tensor, m_inv: torch.Tensor, bound: torch.Tensor, p0: Optional[torch.Tensor] = None, sweeps: int = 4
) -> torch.Tensor:
    """The friction impulse ``p`` (..., 2n) of the module docstring.

    Args:
        v_free: (..., 2n) joint velocities at the end of the step without dry friction.
        m_inv: (..., 2n, 2n) inverse mass matrix (symmetric positive definite).
        bound: (..., 2n) or (2n,) largest impulse per coordinate, ``c_j h`` (N m s, >= 0).
        p0: warm start (..., 2n), e.g. the previous step's impulse; default zeros.
        sweeps: Gauss-Seidel sweeps over the coordinates (>= 1).
    """
    if isinstance(sweeps, bool) or not isinstance(sweeps, int) or sweeps < 1:
        raise ValueError(f"sweeps must be an integer >= 1, got {sweeps!r}")
    bound = bound.expand_as(v_free)
    p = torch.zeros_like(v_free) if p0 is None else torch.maximum(torch.minimum(p0, bound), -bound)
    v = v_free + (m_inv @ p.unsqueeze(-1)).squeeze(-1)
    diag = torch.diagonal(m_inv, dim1=-2, dim2=-1)
    cols = m_inv.transpose(-1, -2)  # cols[..., j, :] = column j of M^-1 (M^-1 is symmetric)
    for _ in range(sweeps):
        for j in range(v_free.shape[-1]):
            pj = p[..., j]
            new = torch.maximum(torch.minimum(pj - v[..., j] / diag[..., j], bound[..., j]), -bound[..., j])
            v = v + cols[..., j, :] * (new - pj).unsqueeze(-1)
            p[..., j] = new
    return p


def mass_matrix_and_tip_jacobian(dyn, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """H(q) (..., 2n, 2n) and d tip / d q (..., 3, 2n) of a ``SnakeDynamics`` from one kinematic pass."""
    st = dyn._chain(q)
    return dyn._mass_matrix(st, q.shape[:-1]), st.tip_jac


__all__ = ["friction_impulse", "mass_matrix_and_tip_jacobian"]
