"""Planar periodic curves (ellipse, circle, Lissajous, figure-eight) and the helix; see the package docstring."""

from __future__ import annotations

import math

import torch

from snake_rl.trajectories.base import Number, Trajectory, _finite, _positive, _vec3, plane_axes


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

    def __init__(
        self,
        center=(0.0, 0.65, 0.0),
        semi_axes=(0.3, 0.15),
        period: Number = 100.0,
        phase: Number = 0.0,
        plane="xz",
        direction: int = 1,
    ) -> None:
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

    def __init__(
        self,
        center=(0.0, 0.65, 0.0),
        radius: Number = 0.3,
        period: Number = 100.0,
        phase: Number = 0.0,
        plane="xz",
        direction: int = 1,
    ) -> None:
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

    def __init__(
        self,
        center=(0.0, 0.65, 0.0),
        amplitudes=(0.3, 0.15),
        freqs=(1, 2),
        delta: float = 0.0,
        period: Number = 100.0,
        phase: Number = 0.0,
        plane="xz",
        direction: int = 1,
    ) -> None:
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

    def __init__(
        self,
        center=(0.0, 0.65, 0.0),
        amplitudes=(0.3, 0.15),
        period: Number = 100.0,
        phase: Number = 0.0,
        plane="xz",
        direction: int = 1,
    ) -> None:
        super().__init__(center, amplitudes, (1, 2), 0.0, period, phase, plane, direction)


class Helix(Circle):
    """Helix: a :class:`Circle` whose centre moves along the normal by ``pitch`` metres per revolution.

    ``duration`` (seconds, > 0) is the span checked for reachability (the helix is not periodic).
    """

    def __init__(
        self,
        center=(0.0, 0.5, 0.0),
        radius: Number = 0.3,
        pitch: Number = 0.1,
        period: Number = 50.0,
        phase: Number = 0.0,
        plane="xz",
        direction: int = 1,
        duration: float = 100.0,
    ) -> None:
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
