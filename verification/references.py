"""Reference signals r(t) for verification scenarios: step, ramp, sinusoid, point-to-point, tabulated.

Every reference is a frozen dataclass whose ``__call__(t)`` is vectorised (scalar in, float out;
array in, array out). ``Step`` and ``Ramp`` are piecewise affine and also expose ``breakpoints`` and
``affine(t) -> (value, slope)`` so the exact simulator can use them as disturbance torques.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _out(t, v):
    return float(v) if np.ndim(t) == 0 else v


@dataclass(frozen=True)
class Step:
    """``r(t) = amplitude`` for ``t >= t0`` (s), else 0."""

    amplitude: float
    t0: float = 0.0

    def __call__(self, t):
        t = np.asarray(t, float)
        return _out(t, np.where(t >= self.t0, self.amplitude, 0.0))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t0,)

    def affine(self, t: float) -> tuple[float, float]:
        """Value and slope on the affine piece that starts at or before ``t``."""
        return (self.amplitude if t >= self.t0 else 0.0), 0.0


@dataclass(frozen=True)
class Ramp:
    """``r(t) = slope * (t - t0)`` for ``t >= t0`` (s), else 0; ``slope`` in units per second."""

    slope: float
    t0: float = 0.0

    def __call__(self, t):
        t = np.asarray(t, float)
        return _out(t, np.where(t >= self.t0, self.slope * (t - self.t0), 0.0))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t0,)

    def affine(self, t: float) -> tuple[float, float]:
        if t >= self.t0:
            return self.slope * (t - self.t0), self.slope
        return 0.0, 0.0


@dataclass(frozen=True)
class Sinusoid:
    """``r(t) = amplitude * sin(omega_rad_s * t + phase)``."""

    amplitude: float
    omega_rad_s: float
    phase: float = 0.0

    def __call__(self, t):
        t = np.asarray(t, float)
        return _out(t, self.amplitude * np.sin(self.omega_rad_s * t + self.phase))


@dataclass(frozen=True)
class PointToPoint:
    """Move from ``q0`` to ``q1`` in ``duration`` s starting at ``t0`` with a 7th-order polynomial.

    ``s = (t - t0)/duration``, ``r = q0 + (q1 - q0)(35 s^4 - 84 s^5 + 70 s^6 - 20 s^7)``: zero
    velocity, acceleration and jerk at both ends; ``q0`` before, ``q1`` after.
    """

    q0: float
    q1: float
    duration: float
    t0: float = 0.0

    def __post_init__(self):
        if not self.duration > 0:
            raise ValueError("duration must be positive")

    def __call__(self, t):
        t = np.asarray(t, float)
        s = np.clip((t - self.t0) / self.duration, 0.0, 1.0)
        p = s**4 * (35.0 + s * (-84.0 + s * (70.0 - 20.0 * s)))
        return _out(t, self.q0 + (self.q1 - self.q0) * p)


@dataclass(frozen=True)
class Tabulated:
    """Linear interpolation through the points ``(t, r)``; held constant outside the table."""

    t: tuple[float, ...]
    r: tuple[float, ...]

    def __post_init__(self):
        t = tuple(float(v) for v in np.ravel(self.t))
        r = tuple(float(v) for v in np.ravel(self.r))
        if len(t) != len(r) or len(t) < 1:
            raise ValueError("t and r must have the same non-zero length")
        if np.any(np.diff(t) <= 0):
            raise ValueError("t must be strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "r", r)

    def __call__(self, t):
        t = np.asarray(t, float)
        return _out(t, np.interp(t, self.t, self.r))
