"""O(n) forward dynamics of the rigid chain: the articulated-body algorithm, structure of arrays.

Featherstone's articulated-body algorithm (ABA), written for the point-mass snake with every
spatial quantity in world coordinates about the world origin (so no frame transforms between
bodies), each link's universal joint treated as one 2-DOF joint (yaw axis w_a = R_{i-1} e_y,
pitch axis w_b = R_{i-1} Ry(alpha_i) e_z, both through the joint point p_i), armature added to
the joint-space inertia D_i and viscous damping to the joint force u_i.

Layout: every scalar of the algorithm is one tensor of the batch shape ("structure of arrays"),
so each operation is a plain elementwise op over the whole batch: no (B, 3) cross products, no
small matrix kernels, no Cholesky. Constants that are Python floats (a zero, a one, a per-link
mass of the unscaled model) are folded away by the helpers below instead of costing an op.
The same code is what ``torch.compile`` fuses into one loop (see ``SnakeDynamics(compile=True)``).

Spatial vectors are pairs (angular, linear) of 3-tuples; a spatial inertia is the triple of
3x3 blocks (A, B, M) of [[A, B], [B^T, M]], A and M symmetric (6 entries: xx xy xz yy yz zz).
"""

from __future__ import annotations

from typing import Sequence, Union

import numpy as np
import torch

Scalar = Union[torch.Tensor, float]

#: below this many elements eager CPU sin/cos go through NumPy, which stays on the calling
#: thread: torch's transcendental kernels open a thread-pool region even for tiny tensors,
#: and that costs a scheduler time slice when the cores are busy (docs/benchmarks.md).
SERIAL_TRIG_NUMEL = 1 << 16


def sincos(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(sin q, cos q); the same values either way, through NumPy for small eager CPU tensors."""
    if (
        q.device.type == "cpu"
        and q.numel() < SERIAL_TRIG_NUMEL
        and not q.requires_grad
        and not torch.compiler.is_compiling()
        and q.dtype in (torch.float32, torch.float64)
    ):
        x = q.numpy()
        return torch.from_numpy(np.asarray(np.sin(x))), torch.from_numpy(np.asarray(np.cos(x)))
    return torch.sin(q), torch.cos(q)


# ------------------------------------------------------------------ scalar helpers that fold Python constants
def _mul(a: Scalar, b: Scalar) -> Scalar:
    if isinstance(a, float):
        if a == 0.0:
            return 0.0
        if a == 1.0:
            return b
    if isinstance(b, float):
        if b == 0.0:
            return 0.0
        if b == 1.0:
            return a
    return a * b


def _add(a: Scalar, b: Scalar) -> Scalar:
    if isinstance(a, float) and a == 0.0:
        return b
    if isinstance(b, float) and b == 0.0:
        return a
    return a + b


def _sub(a: Scalar, b: Scalar) -> Scalar:
    if isinstance(b, float) and b == 0.0:
        return a
    if isinstance(a, float) and a == 0.0:
        return -b
    return a - b


def _fma(c: Scalar, a: Scalar, b: Scalar) -> Scalar:
    """c + a * b with one op where possible."""
    if isinstance(a, float) and isinstance(b, float):
        return _add(c, a * b)
    if (isinstance(a, float) and a == 0.0) or (isinstance(b, float) and b == 0.0):
        return c
    if isinstance(c, float):
        return _add(c, _mul(a, b))
    if isinstance(a, float):
        return torch.add(c, b, alpha=a)
    if isinstance(b, float):
        return torch.add(c, a, alpha=b)
    return torch.addcmul(c, a, b)


def _fms(c: Scalar, a: Scalar, b: Scalar) -> Scalar:
    """c - a * b."""
    if isinstance(a, float):
        return _fma(c, -a, b)
    if isinstance(b, float):
        return _fma(c, a, -b)
    if isinstance(c, float):
        return _sub(c, a * b)
    return torch.addcmul(c, a, b, value=-1.0)


def _dot(u, v) -> Scalar:
    acc: Scalar = 0.0
    for x, y in zip(u, v):
        acc = _fma(acc, x, y)
    return acc


def _cross(u, v):
    return (
        _fms(_mul(u[1], v[2]), u[2], v[1]),
        _fms(_mul(u[2], v[0]), u[0], v[2]),
        _fms(_mul(u[0], v[1]), u[1], v[0]),
    )


def _axpy(y, a: Scalar, x):
    """y + a x for 3-tuples."""
    return tuple(_fma(yi, a, xi) for yi, xi in zip(y, x))


def _scale(a: Scalar, x):
    return tuple(_mul(a, xi) for xi in x)


def _vadd(u, v):
    return tuple(_add(a, b) for a, b in zip(u, v))


def _sym_mv(S, v):
    """Symmetric 3x3 (xx xy xz yy yz zz) times a 3-vector."""
    xx, xy, xz, yy, yz, zz = S
    return (
        _fma(_fma(_mul(xx, v[0]), xy, v[1]), xz, v[2]),
        _fma(_fma(_mul(xy, v[0]), yy, v[1]), yz, v[2]),
        _fma(_fma(_mul(xz, v[0]), yz, v[1]), zz, v[2]),
    )


def _mat_mv(Bm, v):
    """General 3x3 (row-major 9-tuple) times a 3-vector."""
    return tuple(_fma(_fma(_mul(Bm[3 * r], v[0]), Bm[3 * r + 1], v[1]), Bm[3 * r + 2], v[2]) for r in range(3))


def _mat_tmv(Bm, v):
    """Transpose of a general 3x3 times a 3-vector."""
    return tuple(_fma(_fma(_mul(Bm[c], v[0]), Bm[3 + c], v[1]), Bm[6 + c], v[2]) for c in range(3))


_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


# ------------------------------------------------------------------ spatial algebra (about the world origin)
def _crm(v1, v2):
    """Spatial motion cross product v1 x v2 for v = (angular, linear)."""
    w1, l1 = v1
    w2, l2 = v2
    return _cross(w1, w2), _vadd(_cross(w1, l2), _cross(l1, w2))


def _inertia_times(I, m):
    """Spatial inertia (A, B, M) times a motion vector (w, l): the force (A w + B l, B^T w + M l)."""
    A, Bm, M = I
    w, lin = m
    return _vadd(_sym_mv(A, w), _mat_mv(Bm, lin)), _vadd(_mat_tmv(Bm, w), _sym_mv(M, lin))


def _point_mass_inertia(mass: Scalar, c):
    """Spatial inertia about the origin of a point mass at c: [[m cx cx^T, m cx], [m cx^T, m 1]]."""
    cx, cy, cz = c
    mc = _scale(mass, c)
    xx, yy, zz = _mul(mc[0], cx), _mul(mc[1], cy), _mul(mc[2], cz)
    A = (_add(yy, zz), -_mul(mc[0], cy), -_mul(mc[0], cz), _add(xx, zz), -_mul(mc[1], cz), _add(xx, yy))
    # m [c]x = m [[0, -cz, cy], [cz, 0, -cx], [-cy, cx, 0]]
    Bm = (0.0, -mc[2], mc[1], mc[2], 0.0, -mc[0], -mc[1], mc[0], 0.0)
    M = (mass, 0.0, 0.0, mass, 0.0, mass)
    return A, Bm, M


def _sdot(m, f) -> Scalar:
    """Motion-force product m . f."""
    return _add(_dot(m[0], f[0]), _dot(m[1], f[1]))


def _inertia_add(I1, I2):
    return tuple(tuple(_add(a, b) for a, b in zip(X, Y)) for X, Y in zip(I1, I2))


def rigid_forward_dynamics(
    q: torch.Tensor,
    qd: torch.Tensor,
    tau: torch.Tensor,
    lengths: Sequence[Scalar],
    masses: Sequence[Scalar],
    armature: Sequence[Scalar],
    damping: Sequence[Scalar],
    gravity: float,
) -> torch.Tensor:
    """qdd of the rigid chain by the articulated-body algorithm, coordinates first.

    Args:
        q, qd, tau: ``(2n, *batch)`` tensors (coordinate index first), or sequences of 2n
            tensors of the batch shape.
        lengths, masses: n per-link values, each a Python float or a tensor broadcasting
            against ``batch`` (per-env model scaling); or one tensor ``(..., n)``.
        armature, damping: 2n per-coordinate values (floats or tensors), or one tensor ``(2n,)``.
        gravity: g; gravity acts along -y.

    Returns:
        a list of 2n tensors of the batch shape: H^-1 (tau - C qd - G - D qd).
    """
    lengths, masses, armature, damping = (
        x.unbind(-1) if torch.is_tensor(x) else x for x in (lengths, masses, armature, damping)
    )
    n = len(lengths)
    if torch.is_tensor(q):
        sin, cos = (x.unbind(0) for x in sincos(q))
    else:
        sin, cos = zip(*(sincos(x) for x in q))
    qds, taus = (x.unbind(0) if torch.is_tensor(x) else x for x in (qd, tau))

    # ---- pass 1, base to tip: axes, positions, velocities, velocity-product accelerations, bias forces
    X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)  # columns of R_{i-1}
    p = (0.0, 0.0, 0.0)
    v = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    links = []
    for i in range(n):
        ca, sa, cb, sb = cos[2 * i], sin[2 * i], cos[2 * i + 1], sin[2 * i + 1]
        w_a = Y
        X1 = tuple(_fms(_mul(ca, x), sa, z) for x, z in zip(X, Z))  # R Ry: c X - s Z
        Z = tuple(_fma(_mul(sa, x), ca, z) for x, z in zip(X, Z))  # s X + c Z
        w_b = Z
        X = tuple(_fma(_mul(cb, x), sb, y) for x, y in zip(X1, Y))  # R Ry Rz: c X' + s Y
        Y = tuple(_fms(_mul(cb, y), sb, x) for x, y in zip(X1, Y))  # -s X' + c Y
        S_a = (w_a, _cross(p, w_a))
        S_b = (w_b, _cross(p, w_b))
        c = _axpy(p, 0.5 * lengths[i], X)  # centre of mass, Lc = a / 2
        m_a = tuple(_scale(qds[2 * i], x) for x in S_a)
        m_b = tuple(_scale(qds[2 * i + 1], x) for x in S_b)
        v_a = tuple(_vadd(x, y) for x, y in zip(v, m_a))
        v_new = tuple(_vadd(x, y) for x, y in zip(v_a, m_b))
        # velocity-product acceleration: the yaw axis moves with the parent, the pitch axis with the yaw body
        c_acc = tuple(_vadd(x, y) for x, y in zip(_crm(v, m_a), _crm(v_a, m_b)))
        # bias force of the point mass: (c x F, F), F = m omega x (velocity of c)
        w, lin = v_new
        cdot = _vadd(lin, _cross(w, c))
        F = _scale(masses[i], _cross(w, cdot))
        links.append(dict(S=(S_a, S_b), c=c_acc, I=_point_mass_inertia(masses[i], c), pA=(_cross(c, F), F)))
        v = v_new
        p = _axpy(p, lengths[i], X)

    # ---- pass 2, tip to base: articulated inertias and bias forces
    child_I, child_p = None, None
    for i in reversed(range(n)):
        L = links[i]
        I = L["I"] if child_I is None else _inertia_add(L["I"], child_I)
        pA = L["pA"] if child_p is None else tuple(_vadd(x, y) for x, y in zip(L["pA"], child_p))
        S_a, S_b = L["S"]
        U_a, U_b = _inertia_times(I, S_a), _inertia_times(I, S_b)
        d00 = _add(_sdot(S_a, U_a), armature[2 * i])
        d01 = _sdot(S_a, U_b)
        d11 = _add(_sdot(S_b, U_b), armature[2 * i + 1])
        u_a = _fms(_sub(taus[2 * i], _sdot(S_a, pA)), damping[2 * i], qds[2 * i])
        u_b = _fms(_sub(taus[2 * i + 1], _sdot(S_b, pA)), damping[2 * i + 1], qds[2 * i + 1])
        inv_det = 1.0 / _fms(_mul(d00, d11), d01, d01)
        i00, i01, i11 = _mul(d11, inv_det), -_mul(d01, inv_det), _mul(d00, inv_det)
        # K = U D^-1 (two force columns); D^-1 u
        K_a = tuple(tuple(_fma(_mul(x, i00), y, i01) for x, y in zip(ua, ub)) for ua, ub in zip(U_a, U_b))
        K_b = tuple(tuple(_fma(_mul(x, i01), y, i11) for x, y in zip(ua, ub)) for ua, ub in zip(U_a, U_b))
        Du_a = _fma(_mul(i00, u_a), i01, u_b)
        Du_b = _fma(_mul(i01, u_a), i11, u_b)
        L.update(K=(K_a, K_b), Du=(Du_a, Du_b))
        if i == 0:
            break
        # I_a = I - K U^T, p_a = p + I_a c + K u
        A, Bm, M = I
        A = tuple(_fms(_fms(A[k], K_a[0][r], U_a[0][s]), K_b[0][r], U_b[0][s]) for k, (r, s) in enumerate(_SYM))
        Bm = tuple(
            _fms(_fms(Bm[3 * r + s], K_a[0][r], U_a[1][s]), K_b[0][r], U_b[1][s]) for r in range(3) for s in range(3)
        )
        M = tuple(_fms(_fms(M[k], K_a[1][r], U_a[1][s]), K_b[1][r], U_b[1][s]) for k, (r, s) in enumerate(_SYM))
        child_I = (A, Bm, M)
        Ic = _inertia_times(child_I, L["c"])
        child_p = tuple(
            tuple(_fma(_fma(_add(pi, ici), ka, u_a), kb, u_b) for pi, ici, ka, kb in zip(P, IC, KA, KB))
            for P, IC, KA, KB in zip(pA, Ic, K_a, K_b)
        )

    # ---- pass 3, base to tip: accelerations
    a = ((0.0, 0.0, 0.0), (0.0, float(gravity), 0.0))  # -gravity, the base's fictitious acceleration
    qdd = []
    for i in range(n):
        L = links[i]
        a = tuple(_vadd(x, y) for x, y in zip(a, L["c"]))
        K_a, K_b = L["K"]
        qa = _sub(L["Du"][0], _add(_dot(K_a[0], a[0]), _dot(K_a[1], a[1])))
        qb = _sub(L["Du"][1], _add(_dot(K_b[0], a[0]), _dot(K_b[1], a[1])))
        qdd += [qa, qb]
        if i < n - 1:
            S_a, S_b = L["S"]
            a = tuple(
                tuple(_fma(_fma(x, qa, sa), qb, sb) for x, sa, sb in zip(A_, SA, SB)) for A_, SA, SB in zip(a, S_a, S_b)
            )
    return qdd
