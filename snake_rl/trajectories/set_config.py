"""The trajectory set's options, torch-free: :class:`TrajectorySetConfig`, the kinds and the planes.

:func:`~snake_rl.trajectories.sets.make_trajectory_set` (torch) draws the set these settings
describe; the database build's config (:mod:`snake_rl.data.build_config`) checks them without
importing torch (``docs/benchmarks.md``, "Start-up time of the command-line tools").
:mod:`snake_rl.trajectories.sets` re-exports every name here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Optional

KINDS = ("random_spline", "circle", "ellipse", "lissajous", "figure_eight", "helix")
PLANES = ("xz", "xy", "yz")


@dataclass
class TrajectorySetConfig:
    """Composition and parameter ranges of the varied trajectories (all lengths in m, times in s).

    Args:
        include_circle: make trajectory 0 the paper's circle.
        mix: ``{kind: weight}`` with kinds from :data:`KINDS`, weights >= 0, not all 0.
        center_y: (low, high) height of a curve's centre.
        center_offset: largest horizontal distance of a curve's centre from the y axis (>= 0).
        size: (low, high) radius / semi-axis / amplitude (> 0).
        aspect: (low, high) ratio of the second semi-axis / amplitude to the first, in (0, 1].
        period: (low, high) seconds per revolution (> 0).
        planes: planes to choose from (:data:`PLANES`).
        helix_pitch: (low, high) rise per revolution of a helix.
        spline_knot_dt: seconds between the control points of a random spline (> 0).
        spline_max_step: largest distance between consecutive spline control points (> 0).
        reach_margin: usable fraction of the arm's reach, in (0, 1].
        floor: lowest allowed tip height (None: no floor).
        max_tries: draws per trajectory before giving up (>= 1).
    """

    include_circle: bool = True
    mix: dict = field(
        default_factory=lambda: {
            "random_spline": 0.5,
            "circle": 0.1,
            "ellipse": 0.1,
            "lissajous": 0.1,
            "figure_eight": 0.1,
            "helix": 0.1,
        }
    )
    center_y: tuple = (0.45, 0.75)
    center_offset: float = 0.1
    size: tuple = (0.1, 0.3)
    aspect: tuple = (0.4, 1.0)
    period: tuple = (50.0, 100.0)
    planes: tuple = PLANES
    helix_pitch: tuple = (-0.1, 0.1)
    spline_knot_dt: float = 10.0
    spline_max_step: float = 0.25
    reach_margin: float = 0.9
    floor: Optional[float] = 0.05
    max_tries: int = 50

    @classmethod
    def from_dict(cls, d: Optional[dict]) -> TrajectorySetConfig:
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"trajectories: unknown keys {unknown}; allowed {sorted(known)}")
        for key in ("center_y", "size", "aspect", "period", "planes", "helix_pitch"):
            if key in d and d[key] is not None:
                d[key] = tuple(d[key])
        if "mix" in d:
            d["mix"] = dict(d["mix"])
        cfg = cls(**d)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        bad = sorted(set(self.mix) - set(KINDS))
        if bad:
            raise ValueError(f"trajectories.mix: unknown kinds {bad}; allowed {list(KINDS)}")
        if (
            any(not (isinstance(w, (int, float)) and w >= 0) for w in self.mix.values())
            or not sum(self.mix.values()) > 0
        ):
            raise ValueError(f"trajectories.mix: weights must be >= 0 and not all 0, got {self.mix}")
        for name, lo_min in (("center_y", -math.inf), ("size", 0.0), ("period", 0.0), ("helix_pitch", -math.inf)):
            lo, hi = _pair(name, getattr(self, name))
            if not lo_min <= lo <= hi or (lo_min == 0.0 and lo <= 0):
                raise ValueError(
                    f"trajectories.{name}: need low <= high{' and low > 0' if lo_min == 0 else ''}, got {(lo, hi)}"
                )
        lo, hi = _pair("aspect", self.aspect)
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"trajectories.aspect: need 0 < low <= high <= 1, got {(lo, hi)}")
        if not self.center_offset >= 0:
            raise ValueError(f"trajectories.center_offset must be >= 0, got {self.center_offset}")
        if not self.planes or any(p not in PLANES for p in self.planes):
            raise ValueError(f"trajectories.planes must be a non-empty subset of {PLANES}, got {self.planes}")
        if not 0 < self.reach_margin <= 1:
            raise ValueError(f"trajectories.reach_margin must be in (0, 1], got {self.reach_margin}")
        if not (self.spline_knot_dt > 0 and self.spline_max_step > 0):
            raise ValueError("trajectories.spline_knot_dt and spline_max_step must be > 0")
        if isinstance(self.max_tries, bool) or not isinstance(self.max_tries, int) or self.max_tries < 1:
            raise ValueError(f"trajectories.max_tries must be an integer >= 1, got {self.max_tries!r}")


def _pair(name, value) -> tuple[float, float]:
    if len(value) != 2:
        raise ValueError(f"trajectories.{name} must be a (low, high) pair, got {value!r}")
    return float(value[0]), float(value[1])


__all__ = ["KINDS", "PLANES", "TrajectorySetConfig"]
