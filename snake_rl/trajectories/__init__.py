"""Time-parameterised task-space (tip) trajectories for the snake manipulator.

World frame (``docs/snake-model.md``): y points up, x and z are horizontal, the base
of the arm is the origin. Every trajectory maps a tensor of times ``t`` of any shape to

    positions(t)      (*t.shape, 3)   tip position in metres
    velocities(t)     (*t.shape, 3)   d/dt positions
    accelerations(t)  (*t.shape, 3)   d^2/dt^2 positions

Scalar parameters (radius, period, ...) may also be tensors with a batch shape that broadcasts
against ``t.shape[:-1]`` (vectors such as ``center``: ``(..., 3)``): ``Circle(radius=torch.tensor([0.2, 0.3]))``
with ``t`` of shape ``(2, T)`` gives two circles at once, shape ``(2, T, 3)``.

Planar curves live in a plane through ``center`` with unit normal ``n`` and in-plane axes
``u``, ``v = n x u``; a phase angle ``phi`` increasing with time turns counterclockwise when seen
from the tip of ``n`` looking back at the plane. ``plane`` is ``"xz"`` (n = +y, u = +x, so
v = -z), ``"xy"`` (n = +z, u = +x, v = +y), ``"yz"`` (n = +x, u = +y, v = +z) or any normal
vector (u is then the first world axis not parallel to n, projected on the plane).

The paper's circle (Section 4.1) is the default :class:`Circle`:

    p(t) = (0, 0.65, 0) + 0.3 (cos phi, 0, -sin phi),   phi = 2 pi t / 100 s

It starts at (0.3, 0.65, 0) and turns counterclockwise seen from +y (from above): positive
rotation about +y takes +x towards -z, which is also the sense of a positive yaw angle.
Its points lie sqrt(0.65^2 + 0.3^2) = 0.716 m from the base.
"""

from snake_rl.trajectories.base import (
    DEFAULT_CHECK_SAMPLES,
    DEFAULT_REACH_MARGIN,
    MAX_REDRAWS,
    Trajectory,
    plane_axes,
)
from snake_rl.trajectories.planar import Circle, Ellipse, FigureEight, Helix, Lissajous
from snake_rl.trajectories.splines import CatmullRom, RandomSpline, Waypoints

TRAJECTORIES = {
    "circle": Circle,
    "ellipse": Ellipse,
    "lissajous": Lissajous,
    "figure_eight": FigureEight,
    "helix": Helix,
    "waypoints": Waypoints,
    "spline": CatmullRom,
    "random_spline": RandomSpline,
}


def make_trajectory(name: str, **kwargs) -> Trajectory:
    """Build a trajectory by name (for Hydra configs): one of :data:`TRAJECTORIES`' keys."""
    if name not in TRAJECTORIES:
        raise ValueError(f"trajectory name must be one of {sorted(TRAJECTORIES)}, got {name!r}")
    return TRAJECTORIES[name](**kwargs)


def paper_circle(**overrides) -> Circle:
    """The paper's circle: centre (0, 0.65, 0), radius 0.3 m, plane y = 0.65, 100 s, counterclockwise from +y."""
    return Circle(**overrides)


__all__ = [
    "Trajectory",
    "Ellipse",
    "Circle",
    "Lissajous",
    "FigureEight",
    "Helix",
    "Waypoints",
    "CatmullRom",
    "RandomSpline",
    "TRAJECTORIES",
    "make_trajectory",
    "paper_circle",
    "plane_axes",
    "DEFAULT_REACH_MARGIN",
    "DEFAULT_CHECK_SAMPLES",
    "MAX_REDRAWS",
]
