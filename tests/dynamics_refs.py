"""Independent references for the dynamics tests (not part of the package).

- :func:`pin_model` builds the rigid snake in Pinocchio from the conventions in
  ``docs/snake-model.md`` (per link a revolute-Y joint, a massless body, a
  revolute-Z joint carrying the point mass at (Lc, 0, 0), the next joint at (a, 0, 0)).
- :class:`PaperLagrangian` is a slow autograd Euler-Lagrange reference for the paper's
  kinematics, with the centre-of-mass positions written straight from Eqs. (10)-(11).
"""

from __future__ import annotations

import numpy as np
import torch

pin = None  # imported lazily so that modules importing this file can skip without Pinocchio


def pin_model(params):
    """Pinocchio model (and a ``"tip"`` frame) of the rigid chain described by ``params``."""
    global pin
    import pinocchio as _pin

    pin = _pin
    model = pin.Model()
    parent = 0
    placement = pin.SE3.Identity()
    for i in range(params.n_links):
        a, m = params.lengths[i], params.masses[i]
        yaw = model.addJoint(parent, pin.JointModelRY(), placement, f"alpha_{i + 1}")
        model.appendBodyToJoint(yaw, pin.Inertia.Zero(), pin.SE3.Identity())
        pitch = model.addJoint(yaw, pin.JointModelRZ(), pin.SE3.Identity(), f"beta_{i + 1}")
        inertia = pin.Inertia(m, np.array([0.5 * a, 0.0, 0.0]), np.zeros((3, 3)))
        model.appendBodyToJoint(pitch, inertia, pin.SE3.Identity())
        parent = pitch
        placement = pin.SE3(np.eye(3), np.array([a, 0.0, 0.0]))
    model.addFrame(pin.Frame("tip", parent, 0, placement, pin.FrameType.OP_FRAME))
    model.armature = np.array(params.armatures, dtype=float)
    model.gravity.linear = np.array([0.0, -params.gravity, 0.0])
    return model


class PinRef:
    """Pinocchio quantities for one state (numpy float64)."""

    def __init__(self, params):
        self.params = params
        self.model = pin_model(params)
        self.data = self.model.createData()

    def mass_matrix(self, q):
        H = pin.crba(self.model, self.data, q)
        return np.triu(H) + np.triu(H, 1).T

    def bias(self, q, qd):
        return pin.rnea(self.model, self.data, q, qd, np.zeros_like(q))

    def gravity(self, q):
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def forward_dynamics(self, q, qd, tau):
        tau_eff = tau - np.array(self.params.dampings) * qd
        return pin.aba(self.model, self.data, q, qd, tau_eff)

    def joints_and_tip(self, q):
        """(n+1, 3): the yaw-joint origins, then the tip frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        joints = [self.data.oMi[2 * i + 1].translation.copy() for i in range(self.params.n_links)]
        tip_id = self.model.getFrameId("tip")
        joints.append(self.data.oMf[tip_id].translation.copy())
        return np.stack(joints)

    def tip_jacobian(self, q):
        tip_id = self.model.getFrameId("tip")
        J = pin.computeFrameJacobian(self.model, self.data, q, tip_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J[:3]


class PaperLagrangian:
    """Euler-Lagrange reference for the paper kinematics, by autograd on T and V (float64)."""

    def __init__(self, params):
        self.a = torch.tensor(params.lengths, dtype=torch.float64)
        self.m = torch.tensor(params.masses, dtype=torch.float64)
        self.arm = torch.tensor(params.armatures, dtype=torch.float64)
        self.damp = torch.tensor(params.dampings, dtype=torch.float64)
        self.g = params.gravity

    def com(self, q):
        """Centres of mass (n, 3): Eq. (10) for link 1, Eq. (11) extended link by link."""
        alpha, beta = q[0::2], q[1::2]
        A, B = torch.cumsum(alpha, 0), torch.cumsum(beta, 0)
        x = torch.cos(A) * torch.cos(B)
        y = torch.sin(B)
        z = -torch.sin(A) * torch.cos(B)
        lc = 0.5 * self.a
        coms, base = [], torch.zeros(3, dtype=q.dtype)
        for i in range(len(self.a)):
            d = torch.stack([x[i], y[i], z[i]])
            coms.append(base + lc[i] * d)
            base = base + self.a[i] * d
        return torch.stack(coms)

    def kinetic(self, q, qd):
        _, cdot = torch.func.jvp(self.com, (q,), (qd,))
        return 0.5 * (self.m * (cdot**2).sum(-1)).sum() + 0.5 * (self.arm * qd**2).sum()

    def potential(self, q):
        return self.g * (self.m * self.com(q)[:, 1]).sum()

    def mass_matrix(self, q):
        return torch.func.hessian(self.kinetic, argnums=1)(q, torch.zeros_like(q))

    def bias(self, q, qd):
        dT_dqd = torch.func.grad(self.kinetic, argnums=1)
        mixed = torch.func.jacfwd(dT_dqd, argnums=0)(q, qd)  # d/dq (dT/dqd)
        return mixed @ qd - torch.func.grad(self.kinetic, argnums=0)(q, qd) + torch.func.grad(self.potential)(q)

    def gravity(self, q):
        return torch.func.grad(self.potential)(q)

    def forward_dynamics(self, q, qd, tau):
        rhs = tau - self.bias(q, qd) - self.damp * qd
        return torch.linalg.solve(self.mass_matrix(q), rhs)

    def energy(self, q, qd):
        return self.kinetic(q, qd) + self.potential(q)
