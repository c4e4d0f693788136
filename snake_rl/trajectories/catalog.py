"""Trajectories by name (:data:`TRAJECTORIES`, :func:`make_trajectory`: the names of the Hydra configs)
and the paper's circle; exported as ``snake_rl.trajectories.<name>``."""

from __future__ import annotations

from snake_rl.trajectories.base import Trajectory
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
