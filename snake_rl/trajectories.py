"""Time-parameterised task-space (tip) trajectories for the snake manipulator.

World frame (``shared/design/snake-model.md``): y points up, x and z are horizontal, the base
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

from __future__ import annotations

import math
from typing import Optional, Sequence, Union

import torch

Number = Union[float, int, torch.Tensor]

#: Default fraction of the arm's reach that a trajectory may use (see :meth:`Trajectory.check_reachable`).
DEFAULT_REACH_MARGIN = 0.95
#: Redraws per control point of :class:`RandomSpline` before it repeats the previous point.
MAX_REDRAWS = 100
#: Default number of time samples used by :meth:`Trajectory.check_reachable`.
DEFAULT_CHECK_SAMPLES = 2001

_PLANES = {
    "xz": ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
    "xy": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    "yz": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}


def _positive(name: str, value: Number) -> Number:
    v = torch.as_tensor(value, dtype=torch.float64)
    if not bool(torch.isfinite(v).all()) or bool((v <= 0).any()):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return value


def _finite(name: str, value: Number) -> Number:
    if not bool(torch.isfinite(torch.as_tensor(value, dtype=torch.float64)).all()):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _vec3(name: str, value) -> torch.Tensor:
    if isinstance(value, (list, tuple)) and value and all(isinstance(x, torch.Tensor) for x in value):
        value = torch.stack([x.to(torch.float64) for x in value])
    v = torch.as_tensor(value, dtype=torch.float64)
    if v.shape[-1:] != (3,) or not bool(torch.isfinite(v).all()):
        raise ValueError(f"{name} must be finite 3-vector(s) (..., 3), got {value!r}")
    return v


def plane_axes(plane: Union[str, Sequence[float]]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Unit normal ``n`` and in-plane axes ``u``, ``v = n x u`` (float64, shape (3,)) of a plane spec."""
    if isinstance(plane, str):
        if plane not in _PLANES:
            raise ValueError(f"plane must be one of {sorted(_PLANES)} or a normal 3-vector, got {plane!r}")
        n, u = (torch.tensor(a, dtype=torch.float64) for a in _PLANES[plane])
    else:
        n = _vec3("plane", plane)
        if n.dim() != 1 or float(n.norm()) < 1e-9:
            raise ValueError(f"plane normal must be a single non-zero 3-vector, got {plane!r}")
        n = n / n.norm()
        u = None
        for k in range(3):
            e = torch.zeros(3, dtype=torch.float64)
            e[k] = 1.0
            w = e - (e @ n) * n
            if float(w.norm()) > 0.5:
                u = w / w.norm()
                break
        assert u is not None  # some axis is always at least 0.5 out of line with n
    v = torch.linalg.cross(n, u)
    return n, u, v


def _reach_of(params_or_reach) -> float:
    if isinstance(params_or_reach, (int, float)) and not isinstance(params_or_reach, bool):
        return float(params_or_reach)
    reach = getattr(params_or_reach, "reach", None)
    if reach is not None:
        return float(reach)
    lengths = getattr(params_or_reach, "lengths", None)  # a SnakeDynamics
    if isinstance(lengths, torch.Tensor):
        return float(lengths.sum(-1).min())
    raise ValueError(f"params_or_reach must be a float, SnakeParams or SnakeDynamics, got {type(params_or_reach)!r}")


class Trajectory:
    """Base class: subclasses implement :meth:`positions`, :meth:`velocities`, :meth:`accelerations`.

    ``horizon`` (seconds) is the span checked by :meth:`check_reachable`: one period for periodic
    curves, the whole duration otherwise.
    """

    horizon: float = 1.0

    def positions(self, t: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def velocities(self, t: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def accelerations(self, t: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def check_reachable(
        self,
        params_or_reach,
        margin: float = DEFAULT_REACH_MARGIN,
        floor: Optional[float] = None,
        horizon: Optional[float] = None,
        n_samples: int = DEFAULT_CHECK_SAMPLES,
    ) -> "Trajectory":
        """Raise ``ValueError`` if a point is farther from the base than ``margin * reach``.

        Args:
            params_or_reach: the arm's reach in metres, or a ``SnakeParams`` / ``SnakeDynamics``.
            margin: usable fraction of the reach, in (0, 1].
            floor: if given, also reject points with y below it (e.g. 0.0 for a table).
            horizon: span [0, horizon] to check; default :attr:`horizon`.
            n_samples: number of evenly spaced check times (>= 2).
        Returns ``self`` so calls chain.
        """
        if not (0.0 < margin <= 1.0):
            raise ValueError(f"margin must be in (0, 1], got {margin!r}")
        if n_samples < 2:
            raise ValueError(f"n_samples must be >= 2, got {n_samples!r}")
        reach = _reach_of(params_or_reach)
        span = float(self.horizon if horizon is None else horizon)
        t = torch.linspace(0.0, span, n_samples, dtype=torch.float64)
        p = self.positions(t)  # (..., n_samples, 3)
        dist = p.norm(dim=-1)
        limit = margin * reach
        worst = float(dist.max())
        if not math.isfinite(worst):
            raise ValueError(f"{type(self).__name__}: trajectory has non-finite points")
        if worst > limit:
            flat = int(dist.reshape(-1).argmax()) % n_samples
            raise ValueError(
                f"{type(self).__name__} is not reachable: a point at t = {float(t[flat]):.3f} s is "
                f"{worst:.4f} m from the base, more than margin * reach = {margin} * {reach:.4f} = {limit:.4f} m"
            )
        if floor is not None:
            lowest = float(p[..., 1].min())
            if lowest < floor:
                raise ValueError(f"{type(self).__name__} is not reachable: it goes down to y = {lowest:.4f} m, below the floor y = {floor} m")
        return self


class _Planar(Trajectory):
    """c + a(phi) u + b(phi) v with phi = phase + 2 pi direction t / period."""

    def __init__(self, center, period: Number, phase: Number, plane, direction: int) -> None:
        self.center = _vec3("center", center)
        self.period = _positive("period", period)
        self.phase = _finite("phase", phase)
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 (counterclockwise about the normal) or -1, got {direction!r}")
        self.direction = direction
        self.normal, self.u, self.v = plane_axes(plane)
        self.plane = plane
        self.horizon = float(torch.as_tensor(period).max())

    def _setup(self, t: torch.Tensor):
        t = torch.as_tensor(t)
        if not t.is_floating_point():
            t = t.to(torch.float64)
        kw = dict(dtype=t.dtype, device=t.device)
        w = torch.as_tensor(2.0 * math.pi * self.direction, **kw) / torch.as_tensor(self.period, **kw)
        w = w.unsqueeze(-1) if w.dim() else w
        phase = torch.as_tensor(self.phase, **kw)
        phase = phase.unsqueeze(-1) if phase.dim() else phase
        return t, kw, w, phase * 1.0 + w * t

    def _combine(self, a: torch.Tensor, b: torch.Tensor, kw, with_center: bool) -> torch.Tensor:
        u, v = self.u.to(**kw), self.v.to(**kw)
        out = a.unsqueeze(-1) * u + b.unsqueeze(-1) * v
        if with_center:
            c = self.center.to(**kw)
            out = out + (c.unsqueeze(-2) if c.dim() > 1 else c)
        return out

    def _ab(self, phi, k: int, kw):
        """k-th derivative of the in-plane coordinates with respect to phi."""
        raise NotImplementedError

    def positions(self, t):
        t, kw, w, phi = self._setup(t)
        a, b = self._ab(phi, 0, kw)
        return self._combine(a, b, kw, True)

    def velocities(self, t):
        t, kw, w, phi = self._setup(t)
        a, b = self._ab(phi, 1, kw)
        return self._combine(a * w, b * w, kw, False)

    def accelerations(self, t):
        t, kw, w, phi = self._setup(t)
        a, b = self._ab(phi, 2, kw)
        return self._combine(a * w * w, b * w * w, kw, False)


def _sin_deriv(x: torch.Tensor, k: int) -> torch.Tensor:
    """d^k/dx^k sin(x)."""
    return torch.sin(x + 0.5 * math.pi * k)


class Ellipse(_Planar):
    """Ellipse ``c + a cos(phi) u + b sin(phi) v``, phi = phase + 2 pi t / period (direction +1).

    Args:
        center: (3,) or (..., 3) metres.
        semi_axes: (a, b) along u and v, metres (> 0).
        period: seconds per revolution (> 0).
        phase: start angle phi(0) in radians.
        plane: ``"xz"``, ``"xy"``, ``"yz"`` or a normal 3-vector (see the module docstring).
        direction: +1 counterclockwise seen from the tip of the normal, -1 clockwise.
    """

    def __init__(self, center=(0.0, 0.65, 0.0), semi_axes=(0.3, 0.15), period: Number = 100.0,
                 phase: Number = 0.0, plane="xz", direction: int = 1) -> None:
        super().__init__(center, period, phase, plane, direction)
        if len(semi_axes) != 2:
            raise ValueError(f"semi_axes must be two lengths (a, b), got {semi_axes!r}")
        self.semi_axes = (_positive("semi_axes[0]", semi_axes[0]), _positive("semi_axes[1]", semi_axes[1]))

    def _ab(self, phi, k, kw):
        a, b = (torch.as_tensor(s, **kw) for s in self.semi_axes)
        a = a.unsqueeze(-1) if a.dim() else a
        b = b.unsqueeze(-1) if b.dim() else b
        return a * _sin_deriv(phi + 0.5 * math.pi, k), b * _sin_deriv(phi, k)


class Circle(Ellipse):
    """Circle ``c + r (cos phi u + sin phi v)``; the defaults are the paper's circle (see module docstring).

    Args: as :class:`Ellipse`, with ``radius`` (> 0) instead of ``semi_axes``.
    """

    def __init__(self, center=(0.0, 0.65, 0.0), radius: Number = 0.3, period: Number = 100.0,
                 phase: Number = 0.0, plane="xz", direction: int = 1) -> None:
        _positive("radius", radius)
        super().__init__(center, (radius, radius), period, phase, plane, direction)
        self.radius = radius


class Lissajous(_Planar):
    """Lissajous curve ``c + a sin(fa phi + delta) u + b sin(fb phi) v``.

    The defaults (fa = 1, fb = 2, delta = 0) give a figure-eight through ``center`` at t = 0.

    Args:
        center, period, phase, plane, direction: as :class:`Ellipse` (period is that of phi).
        amplitudes: (a, b) metres (> 0).
        freqs: integer frequencies (fa, fb) >= 1.
        delta: phase offset of the u component, radians.
    """

    def __init__(self, center=(0.0, 0.65, 0.0), amplitudes=(0.3, 0.15), freqs=(1, 2), delta: float = 0.0,
                 period: Number = 100.0, phase: Number = 0.0, plane="xz", direction: int = 1) -> None:
        super().__init__(center, period, phase, plane, direction)
        if len(amplitudes) != 2:
            raise ValueError(f"amplitudes must be two lengths (a, b), got {amplitudes!r}")
        self.amplitudes = (_positive("amplitudes[0]", amplitudes[0]), _positive("amplitudes[1]", amplitudes[1]))
        if len(freqs) != 2 or any(int(f) != f or f < 1 for f in freqs):
            raise ValueError(f"freqs must be two integers >= 1, got {freqs!r}")
        self.freqs = (int(freqs[0]), int(freqs[1]))
        self.delta = float(_finite("delta", delta))

    def _ab(self, phi, k, kw):
        a, b = (torch.as_tensor(s, **kw) for s in self.amplitudes)
        a = a.unsqueeze(-1) if a.dim() else a
        b = b.unsqueeze(-1) if b.dim() else b
        fa, fb = self.freqs
        return a * fa**k * _sin_deriv(fa * phi + self.delta, k), b * fb**k * _sin_deriv(fb * phi, k)


class FigureEight(Lissajous):
    """Figure-eight: :class:`Lissajous` with freqs (1, 2) (``amplitudes`` = half width, half height)."""

    def __init__(self, center=(0.0, 0.65, 0.0), amplitudes=(0.3, 0.15), period: Number = 100.0,
                 phase: Number = 0.0, plane="xz", direction: int = 1) -> None:
        super().__init__(center, amplitudes, (1, 2), 0.0, period, phase, plane, direction)


class Helix(Circle):
    """Helix: a :class:`Circle` whose centre moves along the normal by ``pitch`` metres per revolution.

    ``duration`` (seconds, > 0) is the span checked for reachability (the helix is not periodic).
    """

    def __init__(self, center=(0.0, 0.5, 0.0), radius: Number = 0.3, pitch: Number = 0.1, period: Number = 50.0,
                 phase: Number = 0.0, plane="xz", direction: int = 1, duration: float = 100.0) -> None:
        super().__init__(center, radius, period, phase, plane, direction)
        self.pitch = _finite("pitch", pitch)
        self.horizon = float(_positive("duration", duration))

    def _rise(self, t, kw):
        speed = torch.as_tensor(self.pitch, **kw) / torch.as_tensor(self.period, **kw)
        return speed.unsqueeze(-1) if speed.dim() else speed

    def positions(self, t):
        t, kw, _, _ = self._setup(t)
        return super().positions(t) + (self._rise(t, kw) * t).unsqueeze(-1) * self.normal.to(**kw)

    def velocities(self, t):
        t, kw, _, _ = self._setup(t)
        return super().velocities(t) + (self._rise(t, kw) * torch.ones_like(t)).unsqueeze(-1) * self.normal.to(**kw)


class _Piecewise(Trajectory):
    """Shared time handling of knot-based trajectories: knot times ``times`` (K,), increasing."""

    def _locate(self, t: torch.Tensor):
        t = torch.as_tensor(t)
        if not t.is_floating_point():
            t = t.to(torch.float64)
        knots = self.times.to(dtype=t.dtype, device=t.device)
        tc = t.clamp(float(knots[0]), float(knots[-1]))
        idx = (torch.searchsorted(knots, tc.contiguous(), right=True) - 1).clamp(0, len(knots) - 2)
        h = knots[idx + 1] - knots[idx]
        s = (tc - knots[idx]) / h
        inside = ((t >= knots[0]) & (t <= knots[-1])).to(t.dtype)  # derivatives vanish outside
        return t, idx, s, h, inside


class Waypoints(_Piecewise):
    """Straight segments between waypoints, each traversed with a smooth (quintic) time scaling.

    Between waypoints P_k and P_{k+1}: p = P_k + sigma(s) (P_{k+1} - P_k), s = (t - t_k) / (t_{k+1} - t_k),
    sigma(s) = 10 s^3 - 15 s^4 + 6 s^5, so velocity and acceleration are zero at every waypoint and
    the path is exactly the polyline. Before the first / after the last time the tip rests.

    Args:
        points: (K, 3) waypoints, K >= 2.
        segment_time: seconds per segment (> 0), or ``times`` (K,) increasing knot times starting at 0.
        loop: append the first waypoint at the end (closed polygon).
    """

    def __init__(self, points, segment_time: float = 10.0, times: Optional[Sequence[float]] = None, loop: bool = False) -> None:
        pts = _vec3("points", points)
        if pts.dim() != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (K, 3) with K >= 2, got {tuple(pts.shape)}")
        if loop:
            pts = torch.cat([pts, pts[:1]], 0)
        self.points = pts
        if times is None:
            _positive("segment_time", segment_time)
            self.times = torch.arange(pts.shape[0], dtype=torch.float64) * float(segment_time)
        else:
            tt = torch.as_tensor(times, dtype=torch.float64)
            if tt.shape != (pts.shape[0],) or bool((tt[1:] <= tt[:-1]).any()):
                raise ValueError(f"times must be {pts.shape[0]} strictly increasing values, got {times!r}")
            self.times = tt
        self.horizon = float(self.times[-1])

    def _eval(self, t, k):
        t, idx, s, h, inside = self._locate(t)
        kw = dict(dtype=t.dtype, device=t.device)
        P = self.points.to(**kw)
        d = P[idx + 1] - P[idx]
        if k == 0:
            sig = s**3 * (10 - 15 * s + 6 * s * s)
            return P[idx] + sig.unsqueeze(-1) * d
        if k == 1:
            sig = 30 * s * s * (1 - s) ** 2 / h
        else:
            sig = 60 * s * (1 - s) * (1 - 2 * s) / (h * h)
        return (sig * inside).unsqueeze(-1) * d

    def positions(self, t):
        return self._eval(t, 0)

    def velocities(self, t):
        return self._eval(t, 1)

    def accelerations(self, t):
        return self._eval(t, 2)


class CatmullRom(_Piecewise):
    """C1 cubic (uniform Catmull-Rom) spline through control points ``points`` (K, 3) at knot times.

    Tangent at knot k: (P_{k+1} - P_{k-1}) / (t_{k+1} - t_{k-1}); zero at the two ends, so the
    trajectory starts and ends at rest.
    """

    def __init__(self, points, knot_dt: float = 10.0) -> None:
        pts = _vec3("points", points)
        if pts.dim() != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (K, 3) with K >= 2, got {tuple(pts.shape)}")
        _positive("knot_dt", knot_dt)
        self.points = pts
        self.times = torch.arange(pts.shape[0], dtype=torch.float64) * float(knot_dt)
        tang = torch.zeros_like(pts)
        tang[1:-1] = (pts[2:] - pts[:-2]) / (2.0 * knot_dt)
        self.tangents = tang
        self.horizon = float(self.times[-1])

    def _eval(self, t, k):
        t, idx, s, h, inside = self._locate(t)
        kw = dict(dtype=t.dtype, device=t.device)
        P, M = self.points.to(**kw), self.tangents.to(**kw)
        p0, p1, m0, m1 = P[idx], P[idx + 1], M[idx] * h.unsqueeze(-1), M[idx + 1] * h.unsqueeze(-1)
        if k == 0:
            b = (2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2)
            scale = torch.ones_like(s)
        elif k == 1:
            b = (6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s)
            scale = inside / h
        else:
            b = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
            scale = inside / (h * h)
        out = sum(bi.unsqueeze(-1) * x for bi, x in zip(b, (p0, m0, p1, m1)))
        return out * scale.unsqueeze(-1)

    def positions(self, t):
        return self._eval(t, 0)

    def velocities(self, t):
        return self._eval(t, 1)

    def accelerations(self, t):
        return self._eval(t, 2)


class RandomSpline(CatmullRom):
    """A seeded random smooth trajectory: a :class:`CatmullRom` spline through random points in a shell.

    Control points are drawn uniformly in spherical coordinates around the base: distance in
    [r_min, r_max] (fractions of ``reach``), elevation above the horizontal plane in
    [elevation_min, elevation_max] (radians), azimuth in [0, 2 pi); consecutive points are at most
    ``max_step`` metres apart (a draw farther away is pulled towards its predecessor and redrawn if
    that leaves the band). The first point is ``start`` if given.

    Args:
        duration: seconds (> 0); the spline has ceil(duration / knot_dt) + 1 knots.
        knot_dt: seconds between control points (> 0).
        reach: arm reach in metres (1.0 for the 10 x 0.1 m arm).
        r_min, r_max: distance band as fractions of reach, 0 <= r_min < r_max <= 0.95 by default margin.
        elevation_min, elevation_max: radians, in [-pi/2, pi/2].
        max_step: metres between consecutive control points (> 0).
        seed: integer seed of the generator (same seed, same trajectory).
        start: optional (3,) first point.
    """

    def __init__(self, duration: float = 100.0, knot_dt: float = 10.0, reach: float = 1.0, r_min: float = 0.45,
                 r_max: float = 0.85, elevation_min: float = 0.3, elevation_max: float = 1.3,
                 max_step: float = 0.25, seed: int = 0, start=None) -> None:
        _positive("duration", duration)
        _positive("knot_dt", knot_dt)
        _positive("reach", reach)
        _positive("max_step", max_step)
        if not (0.0 <= r_min < r_max <= 1.0):
            raise ValueError(f"need 0 <= r_min < r_max <= 1 (fractions of reach), got r_min={r_min}, r_max={r_max}")
        if not (-math.pi / 2 <= elevation_min <= elevation_max <= math.pi / 2):
            raise ValueError(f"need -pi/2 <= elevation_min <= elevation_max <= pi/2, got {elevation_min}, {elevation_max}")
        g = torch.Generator().manual_seed(int(seed))
        k = int(math.ceil(duration / knot_dt)) + 1

        def draw() -> torch.Tensor:
            r, el, az = (lo + (hi - lo) * float(torch.rand(1, generator=g, dtype=torch.float64))
                         for lo, hi in ((r_min * reach, r_max * reach), (elevation_min, elevation_max), (0.0, 2 * math.pi)))
            return torch.tensor([r * math.cos(el) * math.cos(az), r * math.sin(el), -r * math.cos(el) * math.sin(az)],
                                dtype=torch.float64)

        def inside(p: torch.Tensor) -> bool:
            r = float(p.norm())
            el = math.asin(max(-1.0, min(1.0, float(p[1]) / max(r, 1e-12))))
            tol = 1e-9
            return r_min * reach - tol <= r <= r_max * reach + tol and elevation_min - tol <= el <= elevation_max + tol

        pts = [draw() if start is None else _vec3("start", start).clone()]
        for _ in range(1, k):  # each next point: a draw pulled to within max_step, redrawn until it is in the band
            nxt = pts[-1]
            for _ in range(MAX_REDRAWS):
                cand = draw()
                d = cand - pts[-1]
                if float(d.norm()) > max_step:
                    cand = pts[-1] + d * (max_step / float(d.norm()))
                if inside(cand):
                    nxt = cand
                    break
            pts.append(nxt)
        pts = torch.stack(pts)
        super().__init__(pts, knot_dt)
        self.seed = int(seed)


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
    "Trajectory", "Ellipse", "Circle", "Lissajous", "FigureEight", "Helix", "Waypoints", "CatmullRom",
    "RandomSpline", "TRAJECTORIES", "make_trajectory", "paper_circle", "plane_axes",
]
