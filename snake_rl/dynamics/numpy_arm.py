"""Closed-form dynamics of the 2-link snake arm in plain Python floats / NumPy (float64).

The same model as :class:`~snake_rl.dynamics.SnakeDynamics` (``docs/snake-model.md``),
written loop-free for two links so that one state costs a few hundred float operations instead of
hundreds of small tensor ops: H(q), C(q, qd) qd + G(q) from the centre-of-mass Jacobians, then a
4x4 LDL^T solve. Every vector is expressed in a frame turned with the first joint (``rigid``: R_1,
``paper``: Ry(alpha_1)); dot and cross products do not change under a rotation, and gravity stays
``g (R^T e_y)``, so alpha_1 drops out of the dynamics and many Jacobian entries are constants.

The kernels and the integrator only use ``+ - * /`` and the ``sin`` / ``cos`` passed in, so one
source serves a single state (Python floats with :mod:`math`: the Gymnasium env) and a batch
(NumPy arrays with ``np.sin``: any leading shape, per-row model parameters allowed).
"""

from __future__ import annotations

import functools
import math
import types
from typing import Callable, NamedTuple, Optional, Sequence

import numpy as np

from snake_rl.dynamics.params import INTEGRATORS, SnakeParams

N_LINKS = 2  # the closed form is written for two links


class ArmModel(NamedTuple):
    """Model constants of the kernels (floats, or arrays broadcasting against a batch).

    Derived products are stored once (the kernels unpack the tuple in one go): a state costs
    fewer float operations than with the raw lengths and masses.
    """

    l1: float  # length of link 1 (m)
    lc1: float  # distance joint -> point mass, a_i / 2 (m)
    lc2: float
    m2: float  # point mass of link 2 (kg)
    g: float  # gravity (m/s^2)
    m1lc1: float  # m1 lc1
    m1lc1sq: float  # m1 lc1^2
    h22: float  # m1 lc1^2 + armature_2 (the constant part of H22)
    h44: float  # m2 lc2^2 + armature_4 (rigid: all of H44)
    arm1: float  # armature per coordinate (kg m^2)
    arm2: float
    arm3: float
    arm4: float
    damp1: float  # viscous damping per coordinate (N m s/rad)
    damp2: float
    damp3: float
    damp4: float


def arm_model(
    params: SnakeParams, length_scale=(1.0, 1.0), mass_scale=(1.0, 1.0), lengths=None, masses=None
) -> ArmModel:
    """The :class:`ArmModel` of a 2-link ``params``, lengths and masses times per-link scales.

    ``lengths`` / ``masses`` (2 floats or arrays, e.g. ``SnakeDynamics.scaled``'s) replace the
    scaled values of ``params`` when given.
    """
    if params.n_links != N_LINKS:
        raise ValueError(f"the closed-form arm needs n_links = {N_LINKS}, got {params.n_links}")
    if lengths is None:
        lengths = (params.lengths[0] * length_scale[0], params.lengths[1] * length_scale[1])
    if masses is None:
        masses = (params.masses[0] * mass_scale[0], params.masses[1] * mass_scale[1])
    (a1, a2), (m1, m2) = lengths, masses
    lc1, lc2 = 0.5 * a1, 0.5 * a2
    arm, damp = params.armatures, params.dampings
    return ArmModel(
        a1,
        lc1,
        lc2,
        m2,
        float(params.gravity),
        m1 * lc1,
        m1 * lc1 * lc1,
        m1 * lc1 * lc1 + arm[1],
        m2 * lc2 * lc2 + arm[3],
        *arm,
        *damp,
    )


def solve4(H11, H12, H13, H14, H22, H23, H24, H33, H34, H44, y1, y2, y3, y4):
    """x = H^-1 y for a symmetric positive definite 4x4 H (upper triangle given), by LDL^T."""
    L21, L31, L41 = H12 / H11, H13 / H11, H14 / H11
    D2 = H22 - L21 * H12
    L32, L42 = (H23 - L31 * H12) / D2, (H24 - L41 * H12) / D2
    D3 = H33 - L31 * H13 - L32 * L32 * D2
    L43 = (H34 - L41 * H13 - L42 * L32 * D2) / D3
    D4 = H44 - L41 * H14 - L42 * L42 * D2 - L43 * L43 * D3
    z2 = y2 - L21 * y1
    z3 = y3 - L31 * y1 - L32 * z2
    x4 = (y4 - L41 * y1 - L42 * z2 - L43 * z3) / D4
    x3 = z3 / D3 - L43 * x4
    x2 = z2 / D2 - L32 * x3 - L42 * x4
    return y1 / H11 - L21 * x2 - L31 * x3 - L41 * x4, x2, x3, x4


def rigid_body(P, b1, a2, b2, v1, v2, v3, v4, t1, t2, t3, t4):
    """qdd of the rigid 2-link chain (R_i = R_{i-1} Ry(alpha_i) Rz(beta_i)); frame R_1.

    ``P``: an :class:`ArmModel`; ``t`` is the total joint torque (action + disturbance); damping is
    applied here. ``sin`` / ``cos`` are this module's globals: :func:`bind` makes copies with others.
    """
    l1, lc1, lc2, m2, g, m1lc1, mc1, h22, h44, arm1, arm2, arm3, arm4, e1, e2, e3, e4 = P
    sb1, cb1, sa2, ca2, sb2, cb2 = sin(b1), cos(b1), sin(a2), cos(a2), sin(b2), cos(b2)
    # link 1: angular velocity (world up is e = (sb1, cb1, 0) here) and the qdd = 0 acceleration
    # of its unit-x point, alpha_1 x e_x + w x (w x e_x) with alpha_1 = v1 v2 (cb1, -sb1, 0)
    wx, wy = v1 * sb1, v1 * cb1
    v12 = v1 * v2
    k1x, k1y, k1z = -(wy * wy + v2 * v2), wx * wy, wx * v2 + v12 * sb1
    # link 2: lever r = lc2 R_1^T d_2, centre of mass c = l1 e_x + r
    lcb = lc2 * cb2
    rx, ry, rz = lcb * ca2, lc2 * sb2, -lcb * sa2
    cx = l1 + rx
    # Jacobian columns of c: e x c, e_z x c = (-ry, cx, 0), e_y x r = (rz, 0, -rx), w4 x r = B
    A1, A2, A3 = cb1 * rz, -sb1 * rz, sb1 * ry - cb1 * cx
    B1, B3 = -ry * ca2, ry * sa2
    # omega_2 = w + v3 e_y + v4 (sa2, 0, ca2); alpha_2 = alpha_1 + v3 (w x e_y) + v4 (w_a x w4)
    oy = wy + v3
    Wx, Wz = wx + v4 * sa2, v2 + v4 * ca2
    v4oy = v4 * oy
    ax = v12 * cb1 - v3 * v2 + v4oy * ca2
    ay = v4 * (v2 * sa2 - wx * ca2) - v12 * sb1
    az = v3 * wx - v4oy * sa2
    Wr = Wx * rx + oy * ry + Wz * rz
    W2 = Wx * Wx + oy * oy + Wz * Wz
    # (acceleration of c at qdd = 0) + g e, per unit mass
    fx = l1 * k1x + ay * rz - az * ry + Wx * Wr - rx * W2 + g * sb1
    fy = l1 * k1y + az * rx - ax * rz + oy * Wr - ry * W2 + g * cb1
    fz = l1 * k1z + ax * ry - ay * rx + Wz * Wr - rz * W2
    # generalized force minus bias; link 1's columns are lc1 (0, 0, -cb1) and lc1 (0, 1, 0)
    y1 = t1 - e1 * v1 + mc1 * cb1 * k1z - m2 * (A1 * fx + A2 * fy + A3 * fz)
    y2 = t2 - e2 * v2 - m1lc1 * (lc1 * k1y + g * cb1) - m2 * (cx * fy - ry * fx)
    y3 = t3 - e3 * v3 - m2 * (rz * fx - rx * fz)
    y4 = t4 - e4 * v4 - m2 * (B1 * fx + lcb * fy + B3 * fz)
    # H (H34 = 0: e_y x r is orthogonal to w4 x r), then x = H^-1 y by LDL^T
    H11 = mc1 * cb1 * cb1 + m2 * (rz * rz + A3 * A3) + arm1
    m2rz = m2 * rz
    H12 = -m2rz * (cb1 * ry + sb1 * cx)
    H13 = m2 * (cb1 * rz * rz - A3 * rx)
    H14 = m2 * (A1 * B1 + A2 * lcb + A3 * B3)
    H22 = h22 + m2 * (cx * cx + ry * ry)
    H23 = -m2rz * ry
    H24 = m2 * (cx * lcb - ry * B1)
    H33 = m2 * (rx * rx + rz * rz) + arm3
    return solve4(H11, H12, H13, H14, H22, H23, H24, H33, 0.0, h44, y1, y2, y3, y4)


def paper_body(P, b1, a2, b2, v1, v2, v3, v4, t1, t2, t3, t4):
    """qdd of the paper's 2-link model (Eqs. (10)-(11): angles add up); frame Ry(alpha_1).

    Arguments as :func:`rigid_body`'s.
    """
    l1, lc1, lc2, m2, g, m1lc1, mc1, h22, h44, arm1, arm2, arm3, arm4, e1, e2, e3, e4 = P
    B = b1 + b2
    sb1, cb1, sa2, ca2, sB, cB = sin(b1), cos(b1), sin(a2), cos(a2), sin(B), cos(B)
    # unit directions d1 = (cb1, sb1, 0), d2 = (ca2 cB, sB, -sa2 cB); pitch axes e_z, u2 = (sa2, 0, ca2)
    d2x, d2y, d2z = ca2 * cB, sB, -sa2 * cB
    # d d_i / dA_i = e_y x d_i: (0, 0, -cb1), (d2z, 0, -d2x); d d_i / dB_i = u_i x d_i:
    # (-sb1, cb1, 0), (-ca2 sB, cB, sa2 sB)
    f2x, f2z = -ca2 * sB, sa2 * sB
    # second derivatives of d_i at qdd = 0: alpha x d + w (w . d) - d |w|^2
    # link 1: w = (0, v1, v2), alpha = v1 v2 e_x
    wd = v1 * sb1
    w2 = v1 * v1 + v2 * v2
    g1x, g1y, g1z = -cb1 * w2, v1 * wd - sb1 * w2, v1 * v2 * sb1 + v2 * wd
    # link 2: w = Ad e_y + Bd u2, alpha = Ad Bd (ca2, 0, -sa2), Ad = v1 + v3, Bd = v2 + v4
    Ad, Bd = v1 + v3, v2 + v4
    Wx, Wz = Bd * sa2, Bd * ca2
    AB = Ad * Bd
    ax, az = AB * ca2, -AB * sa2
    Wd = Wx * d2x + Ad * d2y + Wz * d2z
    W2 = Ad * Ad + Bd * Bd
    g2x = Wx * Wd - az * d2y - d2x * W2
    g2y = az * d2x - ax * d2z + Ad * Wd - d2y * W2
    g2z = ax * d2y + Wz * Wd - d2z * W2
    # accelerations per unit mass plus gravity (e_y stays e_y under Ry)
    h2x, h2y, h2z = l1 * g1x + lc2 * g2x, l1 * g1y + lc2 * g2y + g, l1 * g1z + lc2 * g2z
    # Jacobian of c2: [l1 e1 + lc2 e2, l1 f1 + lc2 f2, lc2 e2, lc2 f2]; of c1: lc1 [e1, f1, 0, 0]
    Jcx, Jcz = lc2 * d2z, -lc2 * d2x
    Jax, Jaz = Jcx, Jcz - l1 * cb1
    Jdx, Jdy, Jdz = lc2 * f2x, lc2 * cB, lc2 * f2z
    Jbx, Jby, Jbz = Jdx - l1 * sb1, Jdy + l1 * cb1, Jdz
    y1 = t1 - e1 * v1 + m1lc1 * cb1 * lc1 * g1z - m2 * (Jax * h2x + Jaz * h2z)
    y2 = t2 - e2 * v2 - m1lc1 * (cb1 * (lc1 * g1y + g) - sb1 * lc1 * g1x) - m2 * (Jbx * h2x + Jby * h2y + Jbz * h2z)
    y3 = t3 - e3 * v3 - m2 * (Jcx * h2x + Jcz * h2z)
    y4 = t4 - e4 * v4 - m2 * (Jdx * h2x + Jdy * h2y + Jdz * h2z)
    H11 = mc1 * cb1 * cb1 + m2 * (Jax * Jax + Jaz * Jaz) + arm1
    H12 = m2 * (Jax * Jbx + Jaz * Jbz)
    H13 = m2 * (Jax * Jcx + Jaz * Jcz)
    H14 = m2 * (Jax * Jdx + Jaz * Jdz)
    H22 = h22 + m2 * (Jbx * Jbx + Jby * Jby + Jbz * Jbz)
    H23 = m2 * (Jbx * Jcx + Jbz * Jcz)
    H24 = m2 * (Jbx * Jdx + Jby * Jdy + Jbz * Jdz)
    H33 = m2 * (Jcx * Jcx + Jcz * Jcz) + arm3
    H34 = m2 * (Jcx * Jdx + Jcz * Jdz)
    # H44 = m2 |lc2 f2|^2 + arm4 = h44, as |lc2 f2|^2 = lc2^2
    return solve4(H11, H12, H13, H14, H22, H23, H24, H33, H34, h44, y1, y2, y3, y4)


#: the qdd bodies by kinematics; each reads ``sin`` / ``cos`` from its globals
BODIES = {"rigid": rigid_body, "paper": paper_body}
sin, cos = math.sin, math.cos  # the bodies' defaults: one state in Python floats


def rebind(fn: Callable, name: str, **names) -> Callable:
    """A copy of ``fn`` (same code) whose globals ``names`` are replaced, named ``name``."""
    out = types.FunctionType(fn.__code__, {**fn.__globals__, **names}, name)
    out.__qualname__ = name  # Numba's on-disk cache is keyed by it: one entry per binding
    return out


def _suffix(sin: Callable) -> str:
    return "" if sin is math.sin else "_array"


@functools.cache
def bind(kinematics: str, sin: Callable = math.sin, cos: Callable = math.cos) -> Callable:
    """The qdd body of ``kinematics`` with ``sin`` / ``cos`` as given (``np.sin``: any batch shape).

    The copy shares the body's code; only the two globals differ, so the Python-float, NumPy and
    :mod:`snake_rl.dynamics.numba_arm` kernels are one source.
    """
    if kinematics not in BODIES:
        raise ValueError(f"kinematics must be one of {sorted(BODIES)}, got {kinematics!r}")
    return rebind(BODIES[kinematics], f"{kinematics}_qdd{_suffix(sin)}", sin=sin, cos=cos)


@functools.cache
def stepper(kinematics: str, sin: Callable = math.sin, cos: Callable = math.cos) -> Callable:
    """``step(q, qd, tau, P, h, substeps, rk4)`` (see :func:`_step`) with ``bind``'s qdd."""
    qdd = bind(kinematics, sin, cos)
    return rebind(_step, f"{kinematics}_step{_suffix(sin)}", qdd=qdd)


def qdd_rigid(P: ArmModel, sin: Callable = math.sin, cos: Callable = math.cos) -> Callable:
    """``qdd(b1, a2, b2, v1, v2, v3, v4, t1, t2, t3, t4)`` of the rigid chain with model ``P``."""
    return functools.partial(bind("rigid", sin, cos), P)


def qdd_paper(P: ArmModel, sin: Callable = math.sin, cos: Callable = math.cos) -> Callable:
    """``qdd(b1, a2, b2, v1, v2, v3, v4, t1, t2, t3, t4)`` of the paper's model with model ``P``."""
    return functools.partial(bind("paper", sin, cos), P)


KERNELS = {"rigid": qdd_rigid, "paper": qdd_paper}


def qdd(P, *state):
    """The global that :func:`_step` calls; :func:`stepper` binds it to a body (this one refuses)."""
    raise TypeError("numpy_arm._step is a template: use stepper(kinematics)")


def _step(q, qd, tau, P, h: float, substeps: int, rk4: bool):
    """(q, qd) after ``substeps`` integrator steps of ``h`` s under the constant torque ``tau``.

    ``q``, ``qd``, ``tau``: 4-sequences of floats (or of arrays of one batch shape); ``P``: the
    :class:`ArmModel`. ``qdd`` is a global that :func:`stepper` binds to a body. The RK4 stages
    are those of :meth:`SnakeDynamics.step`; ``rk4``: RK4 when true, else semi-implicit Euler (a bool,
    not the integrator's name: Numba's dispatcher types a bool on its fast path and a string on its
    slow one). Numba compiles this same function (:mod:`snake_rl.dynamics.numba_arm`).
    """
    q1, q2, q3, q4 = q
    v1, v2, v3, v4 = qd
    t1, t2, t3, t4 = tau
    hh, h6 = 0.5 * h, h / 6.0
    for _ in range(substeps):
        if rk4:
            a1, a2, a3, a4 = qdd(P, q2, q3, q4, v1, v2, v3, v4, t1, t2, t3, t4)
            u1, u2, u3, u4 = v1 + hh * a1, v2 + hh * a2, v3 + hh * a3, v4 + hh * a4
            b1, b2, b3, b4 = qdd(P, q2 + hh * v2, q3 + hh * v3, q4 + hh * v4, u1, u2, u3, u4, t1, t2, t3, t4)
            w1, w2, w3, w4 = v1 + hh * b1, v2 + hh * b2, v3 + hh * b3, v4 + hh * b4
            c1, c2, c3, c4 = qdd(P, q2 + hh * u2, q3 + hh * u3, q4 + hh * u4, w1, w2, w3, w4, t1, t2, t3, t4)
            x1, x2, x3, x4 = v1 + h * c1, v2 + h * c2, v3 + h * c3, v4 + h * c4
            d1, d2, d3, d4 = qdd(P, q2 + h * w2, q3 + h * w3, q4 + h * w4, x1, x2, x3, x4, t1, t2, t3, t4)
            q1 = q1 + h6 * (v1 + 2 * u1 + 2 * w1 + x1)
            q2 = q2 + h6 * (v2 + 2 * u2 + 2 * w2 + x2)
            q3 = q3 + h6 * (v3 + 2 * u3 + 2 * w3 + x3)
            q4 = q4 + h6 * (v4 + 2 * u4 + 2 * w4 + x4)
            v1 = v1 + h6 * (a1 + 2 * b1 + 2 * c1 + d1)
            v2 = v2 + h6 * (a2 + 2 * b2 + 2 * c2 + d2)
            v3 = v3 + h6 * (a3 + 2 * b3 + 2 * c3 + d3)
            v4 = v4 + h6 * (a4 + 2 * b4 + 2 * c4 + d4)
        else:
            a1, a2, a3, a4 = qdd(P, q2, q3, q4, v1, v2, v3, v4, t1, t2, t3, t4)
            v1, v2, v3, v4 = v1 + h * a1, v2 + h * a2, v3 + h * a3, v4 + h * a4
            q1, q2, q3, q4 = q1 + h * v1, q2 + h * v2, q3 + h * v3, q4 + h * v4
    return (q1, q2, q3, q4), (v1, v2, v3, v4)


def tip_position(q, P: ArmModel, kinematics: str, sin=math.sin, cos=math.cos):
    """World position (x, y, z) of the tip of the 2-link arm at ``q`` (4 floats or arrays)."""
    a1, b1, a2, b2 = q
    sa1, ca1, sb1, cb1 = sin(a1), cos(a1), sin(b1), cos(b1)
    X = (ca1 * cb1, sb1, -sa1 * cb1)
    if kinematics == "paper":
        A, B = a1 + a2, b1 + b2
        cB = cos(B)
        d2 = (cos(A) * cB, sin(B), -sin(A) * cB)
    else:  # R_1 (ca2 cb2, sb2, -sa2 cb2) with R_1's columns X, Y, Z
        sa2, ca2, sb2, cb2 = sin(a2), cos(a2), sin(b2), cos(b2)
        ux, uy, uz = ca2 * cb2, sb2, -sa2 * cb2
        Y, Z = (-ca1 * sb1, cb1, sa1 * sb1), (sa1, 0.0 * sa1, ca1)
        d2 = tuple(ux * x + uy * y + uz * z for x, y, z in zip(X, Y, Z))
    l1, l2 = P.l1, 2.0 * P.lc2
    return tuple(l1 * x + l2 * d for x, d in zip(X, d2))


#: what a blown-up state can raise in Python float arithmetic (torch gives NaN / LinAlgError instead)
FLOAT_ERRORS = (ZeroDivisionError, OverflowError, ValueError)

#: batches up to this size run row by row in Python floats (each NumPy op on a small array costs
#: about as much as a whole row's op); larger ones as NumPy arrays (``docs/benchmarks.md``)
ROW_LOOP_MAX_BATCH = 32


def batch_step(
    params: SnakeParams,
    q: np.ndarray,
    qd: np.ndarray,
    tau: np.ndarray,
    h: float,
    substeps: int,
    integrator: str,
    lengths: Optional[np.ndarray] = None,
    masses: Optional[np.ndarray] = None,
    row_step: Optional[Callable] = None,
):
    """:func:`stepper`'s step for float64 ``(B, 4)`` states; ``lengths`` / ``masses`` ``(B, 2)`` per-row models or ``None``.

    Returns ``(q, qd)`` as ``(B, 4)`` arrays; row by row up to :data:`ROW_LOOP_MAX_BATCH` rows,
    each row through ``row_step`` (default: the Python-float ``stepper``; ``SnakeDynamics`` passes
    the Numba-compiled one when Numba is installed, the same function compiled: bit-identical
    results, ``tests/test_dynamics_fast_closed_form.py``).
    """
    B, rk4 = q.shape[0], integrator == "rk4"
    if B > ROW_LOOP_MAX_BATCH:
        cols = lambda x: None if x is None else tuple(x.T)  # noqa: E731
        P = arm_model(params, lengths=cols(lengths), masses=cols(masses))
        with np.errstate(all="ignore"):  # a blown-up row turns non-finite, as in torch
            step = stepper(params.kinematics, np.sin, np.cos)
            q1, qd1 = step(tuple(q.T), tuple(qd.T), tuple(tau.T), P, h, substeps, rk4)
        return np.stack(q1, -1), np.stack(qd1, -1)
    step = row_step or stepper(params.kinematics)
    shared = arm_model(params) if lengths is None and masses is None else None
    rows_q, rows_qd = [], []
    for i, (qi, qdi, ti) in enumerate(zip(q.tolist(), qd.tolist(), tau.tolist())):
        P = shared or arm_model(
            params,
            lengths=None if lengths is None else lengths[i].tolist(),
            masses=None if masses is None else masses[i].tolist(),
        )
        try:
            qi, qdi = step(tuple(qi), tuple(qdi), tuple(ti), P, h, substeps, rk4)
        except FLOAT_ERRORS:  # a blown-up row turns non-finite, as in torch
            qi = qdi = (math.nan,) * (2 * N_LINKS)
        rows_q.append(qi)
        rows_qd.append(qdi)
    return np.array(rows_q, dtype=np.float64), np.array(rows_qd, dtype=np.float64)


class NumpyArm:
    """The 2-link arm on arrays: ``SnakeDynamics``' interface for NumPy float64 states ``(..., 4)``.

    Args:
        params: a 2-link :class:`SnakeParams` (``rigid`` or ``paper`` kinematics).
        integrator: ``"rk4"`` or ``"semi_implicit_euler"``; substeps: integrator steps per :meth:`step`.
    """

    def __init__(self, params: SnakeParams, integrator: str = "rk4", substeps: int = 1) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.params, self.integrator, self.substeps = params, integrator, substeps
        self.model = arm_model(params)
        self.qdd = KERNELS[params.kinematics](self.model, np.sin, np.cos)
        self._step = stepper(params.kinematics, np.sin, np.cos)

    @staticmethod
    def _cols(x) -> Sequence[np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (2 * N_LINKS,):
            raise ValueError(f"states must have shape (..., {2 * N_LINKS}), got {x.shape}")
        return tuple(np.moveaxis(x, -1, 0))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """qdd = H^-1 (tau - C qd - G - D qd), ``(..., 4)``."""
        q, qd, tau = self._cols(q), self._cols(qd), self._cols(tau)
        out = self.qdd(*q[1:], *qd, *tau)
        return np.stack(np.broadcast_arrays(*out), -1)

    def step(self, q, qd, tau, dt: float):
        """(q, qd) after ``dt`` s under constant ``tau`` (integrator and substeps as configured)."""
        if not (isinstance(dt, (int, float)) and 0 < dt < math.inf):
            raise ValueError(f"dt must be a finite float > 0, got {dt!r}")
        q1, qd1 = self._step(
            self._cols(q),
            self._cols(qd),
            self._cols(tau),
            self.model,
            float(dt) / self.substeps,
            self.substeps,
            self.integrator == "rk4",
        )
        return np.stack(np.broadcast_arrays(*q1), -1), np.stack(np.broadcast_arrays(*qd1), -1)

    def tip_position(self, q) -> np.ndarray:
        """Tip position ``(..., 3)``."""
        out = tip_position(self._cols(q), self.model, self.params.kinematics, np.sin, np.cos)
        return np.stack(np.broadcast_arrays(*out), -1)
