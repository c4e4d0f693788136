"""Physical parameters of an N-link snake manipulator, validated on construction.

Conventions (frames, coordinate order, kinematic models) are those of
``docs/snake-model.md``: q = [alpha_1, beta_1, ..., alpha_N, beta_N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence, Union

KINEMATICS = ("rigid", "paper")
#: Integrators of ``SnakeDynamics.step`` (and of the NumPy closed form).
INTEGRATORS = ("rk4", "semi_implicit_euler")
#: ``SnakeDynamics(algorithm=...)`` (:mod:`snake_rl.dynamics.model`): the forward dynamics' solver.
ALGORITHMS = ("auto", "aba", "cholesky", "closed_form", "compiled")

FloatOrSeq = Union[float, Sequence[float]]


def _as_list(name: str, value: FloatOrSeq, size: int, *, positive: bool) -> list[float]:
    """Broadcast ``value`` to ``size`` floats and check its range; errors name the field."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        values = [float(value)] * size
    else:
        if isinstance(value, (str, bytes)):
            raise ValueError(f"{name} must be a float or a sequence of {size} floats, got {value!r}")
        try:
            values = [float(v) for v in value]  # type: ignore[union-attr]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a float or a sequence of {size} floats, got {value!r}") from exc
        if len(values) != size:
            raise ValueError(f"{name} must have {size} values (one per entry), got {len(values)}")
    for v in values:
        if not math.isfinite(v) or (v <= 0.0 if positive else v < 0.0):
            allowed = "> 0" if positive else ">= 0"
            raise ValueError(f"{name} must be finite and {allowed}, got {v!r}")
    return values


@dataclass(frozen=True)
class SnakeParams:
    """Parameters of the snake chain.

    Args:
        n_links: number of links N (>= 1); the chain has 2N coordinates.
        link_length: a_i in metres, one float for all links or N values (> 0).
        link_mass: point mass m_i in kg at the link centre, one float or N values (> 0).
        gravity: g in m/s^2 (finite, >= 0); gravity acts along -y.
        armature: reflected rotor inertia per coordinate in kg m^2, one float or 2N values (>= 0).
        damping: viscous damping per coordinate in N m s/rad, one float or 2N values (>= 0).
        kinematics: ``"rigid"`` (universal-joint chain, default) or ``"paper"`` (Eqs. (10)-(11)).
    """

    n_links: int = 2
    link_length: FloatOrSeq = 0.3
    link_mass: FloatOrSeq = 0.5
    gravity: float = 9.81
    armature: FloatOrSeq = 1e-3
    damping: FloatOrSeq = 0.0
    kinematics: str = "rigid"
    # Normalised copies, filled in __post_init__.
    lengths: tuple = field(init=False, repr=False, compare=False)
    masses: tuple = field(init=False, repr=False, compare=False)
    armatures: tuple = field(init=False, repr=False, compare=False)
    dampings: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.n_links, bool) or not isinstance(self.n_links, int) or self.n_links < 1:
            raise ValueError(f"n_links must be an integer >= 1, got {self.n_links!r}")
        n = self.n_links
        set_ = object.__setattr__
        set_(self, "lengths", tuple(_as_list("link_length", self.link_length, n, positive=True)))
        set_(self, "masses", tuple(_as_list("link_mass", self.link_mass, n, positive=True)))
        set_(self, "armatures", tuple(_as_list("armature", self.armature, 2 * n, positive=False)))
        set_(self, "dampings", tuple(_as_list("damping", self.damping, 2 * n, positive=False)))
        g = self.gravity
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not math.isfinite(g) or g < 0:
            raise ValueError(f"gravity must be a finite float >= 0, got {g!r}")
        if self.kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, got {self.kinematics!r}")

    @property
    def n_dof(self) -> int:
        return 2 * self.n_links

    @property
    def reach(self) -> float:
        """Length of the fully stretched chain (m)."""
        return float(sum(self.lengths))
