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

The names are imported from their modules at first use (:mod:`snake_rl.lazy`).
"""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.trajectories.base": [
            "Trajectory",
            "plane_axes",
            "DEFAULT_REACH_MARGIN",
            "DEFAULT_CHECK_SAMPLES",
            "MAX_REDRAWS",
        ],
        "snake_rl.trajectories.planar": ["Ellipse", "Circle", "Lissajous", "FigureEight", "Helix"],
        "snake_rl.trajectories.splines": ["Waypoints", "CatmullRom", "RandomSpline"],
        "snake_rl.trajectories.catalog": ["TRAJECTORIES", "make_trajectory", "paper_circle"],
    },
)
