"""MuJoCo (MJCF) model of the rigid snake chain, the peer for benchmarks and a cross-check.

The model follows ``docs/snake-model.md``: one body per link, placed at the tip of
the previous link, with two hinges (yaw about the body's y axis, then pitch about its z axis;
MuJoCo composes a body's joints in order, so R_i = R_{i-1} Ry(alpha_i) Rz(beta_i)), a point
mass at (Lc_i, 0, 0) with a negligible inertia, MuJoCo's native joint armature and damping, one
unlimited motor per coordinate (gear 1, so ctrl is the joint torque), gravity along -y and no
contacts. ``mujoco`` is imported only by :func:`mujoco_model`.
"""

from __future__ import annotations

from snake_rl.dynamics.params import SnakeParams

MUJOCO_INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")

#: rotational inertia of each point mass, as a fraction of m_i a_i^2 (MuJoCo needs it > 0)
DEFAULT_INERTIA_FRACTION = 1e-10


def snake_mjcf(
    params: SnakeParams,
    dt: float = 0.005,
    integrator: str = "RK4",
    inertia_fraction: float = DEFAULT_INERTIA_FRACTION,
) -> str:
    """MJCF XML text of the rigid chain ``params`` with time step ``dt`` (s).

    Args:
        params: the chain; only ``kinematics="rigid"`` has a MuJoCo counterpart.
        dt: MuJoCo ``timestep`` in seconds (> 0).
        integrator: MuJoCo integrator name, one of :data:`MUJOCO_INTEGRATORS`.
        inertia_fraction: rotational inertia of each point mass as a fraction of m a^2 (> 0).
    """
    if params.kinematics != "rigid":
        raise ValueError(f"kinematics must be 'rigid' for a MuJoCo model, got {params.kinematics!r}")
    if not (isinstance(dt, (int, float)) and 0 < dt < float("inf")):
        raise ValueError(f"dt must be a finite float > 0, got {dt!r}")
    if integrator not in MUJOCO_INTEGRATORS:
        raise ValueError(f"integrator must be one of {MUJOCO_INTEGRATORS}, got {integrator!r}")
    if not (inertia_fraction > 0):
        raise ValueError(f"inertia_fraction must be > 0, got {inertia_fraction!r}")
    n = params.n_links
    lines = [
        '<mujoco model="snake">',
        '  <compiler angle="radian" autolimits="false"/>',
        f'  <option timestep="{dt!r}" integrator="{integrator}" gravity="0 {-params.gravity!r} 0">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <worldbody>",
    ]
    indent = "    "
    for i in range(n):
        a, m = params.lengths[i], params.masses[i]
        pos = 0.0 if i == 0 else params.lengths[i - 1]
        inertia = inertia_fraction * m * a * a
        lines.append(f'{indent}<body name="link{i + 1}" pos="{pos!r} 0 0">')
        for k, (name, axis) in enumerate((("alpha", "0 1 0"), ("beta", "0 0 1"))):
            j = 2 * i + k
            lines.append(
                f'{indent}  <joint name="{name}_{i + 1}" type="hinge" axis="{axis}" limited="false"'
                f' armature="{params.armatures[j]!r}" damping="{params.dampings[j]!r}"/>'
            )
        lines.append(
            f'{indent}  <inertial pos="{0.5 * a!r} 0 0" mass="{m!r}"'
            f' diaginertia="{inertia!r} {inertia!r} {inertia!r}"/>'
        )
        indent += "  "
    for i in reversed(range(n)):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    for i in range(n):
        for name in ("alpha", "beta"):
            lines.append(f'    <motor joint="{name}_{i + 1}" gear="1" ctrllimited="false"/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines)


def mujoco_model(params: SnakeParams, dt: float = 0.005, integrator: str = "RK4", **kwargs):
    """A compiled ``mujoco.MjModel`` of :func:`snake_mjcf` (needs the ``mujoco`` package)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(snake_mjcf(params, dt=dt, integrator=integrator, **kwargs))
