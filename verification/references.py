"""Reference signals for single joints and robots: the value and its first two derivatives at t.

One family for both simulators. A reference is *scalar* when all its fields are scalars, and a vector
over the joints (shape ``(n,)``) when any field is a sequence (the others broadcast); a single joint is
the scalar case. ``r(t)`` is vectorised: a float for a scalar reference at a scalar ``t``, else an
array of shape ``np.shape(t) + r.shape`` (what the single-joint simulator reads).
``r.derivatives(t)`` gives ``(r, dr/dt, d²r/dt²)`` with the same shapes (what the robot simulator
reads). ``breakpoints`` lists the times (s) where a reference is not smooth; simulators restart there.

References with ``traceable = True`` also give ``constants(t)``, the numbers of the smooth piece that
contains ``t``, and ``symbolic(t, c)``, the three values on that piece written in plain arithmetic and
numpy functions so that CasADi symbols for ``t`` and ``c`` trace through them (the robot simulator's
CVODES strategy). :class:`Step` and :class:`Ramp` are piecewise affine and also give
``affine(t) -> (value, slope)``, so that the exact single-joint simulator can use them as disturbance
torques. Vector fields are stored as tuples: references compare and hash as values.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["PointToPoint", "Ramp", "Reference", "Sinusoid", "Step", "Tabulated", "Waypoints"]


def _field(x):
    """A field as stored: a float, or a tuple of floats (one per joint)."""
    a = np.asarray(x, float)
    if a.ndim == 0:
        return float(a)
    if a.ndim == 1:
        return tuple(a.tolist())
    raise ValueError("a reference field is a scalar or one value per joint")


def _arrays(*values) -> tuple[tuple[int, ...], list]:
    """The common shape of ``values`` and the values broadcast to it (floats when scalar)."""
    shape = np.broadcast_shapes(*(np.shape(v) for v in values))
    if shape == ():
        return shape, [float(v) for v in values]
    return shape, [np.broadcast_to(np.asarray(v, float), shape).copy() for v in values]


def _copy(v):
    return v.copy() if isinstance(v, np.ndarray) else v


def _is_scalar(t) -> bool:
    # a float first: the robot simulator asks at one time per call, many times per step
    return isinstance(t, float | int) or np.ndim(t) == 0


def _poly7(tau):
    """The rest-to-rest 7th-order polynomial s(tau) on [0, 1] and its first two derivatives: zero
    velocity, acceleration and jerk at both ends (arithmetic only: floats, arrays or CasADi symbols)."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    s = t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3)
    ds = t3 * (140.0 - 420.0 * tau + 420.0 * t2 - 140.0 * t3)
    dds = t2 * (420.0 - 1680.0 * tau + 2100.0 * t2 - 840.0 * t3)
    return s, ds, dds


class Reference:
    """Base of the reference signals: a desired joint motion ``t -> r`` with its derivatives.

    Subclasses are frozen dataclasses; see the module docstring for the shapes.
    """

    #: ``constants`` and ``symbolic`` give the reference's pieces for tracing.
    traceable: ClassVar[bool] = False
    _shape: tuple[int, ...] = ()

    @property
    def shape(self) -> tuple[int, ...]:
        """``()`` for a single joint, ``(n,)`` for ``n`` joints."""
        return self._shape

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times where the reference or a derivative jumps, s."""
        return ()

    def __call__(self, t):
        return self.derivatives(t)[0]

    def derivatives(self, t):
        """``(r, dr/dt, d²r/dt²)`` at ``t`` (s): units, units/s, units/s²."""
        raise NotImplementedError

    def constants(self, t: float) -> np.ndarray:
        """The numbers ``c`` of the smooth piece that contains ``t`` (traceable references)."""
        raise NotImplementedError(f"{type(self).__name__} has no symbolic form")

    def symbolic(self, t, c):
        """``(r, dr/dt, d²r/dt²)`` on the piece with constants ``c``, in arithmetic that traces."""
        raise NotImplementedError(f"{type(self).__name__} has no symbolic form")

    def _grid(self, t):
        t = np.asarray(t, float)
        return t[..., None] if self._shape else t

    def _out(self, t, v):
        return float(v) if not self._shape and np.ndim(t) == 0 else v


def _set(obj, **values) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)


@dataclass(frozen=True)
class Step(Reference):
    """``r(t) = offset + amplitude`` for ``t >= t0`` (s), else ``offset``; zero derivatives.

    Parameters
    ----------
    amplitude : float or sequence
        Size of the step (per joint).
    t0 : float
        Time of the step, s.
    offset : float or sequence
        Value before the step.
    """

    amplitude: float | tuple[float, ...]
    t0: float = 0.0
    offset: float | tuple[float, ...] = 0.0

    traceable: ClassVar[bool] = True

    def __post_init__(self):
        _set(self, amplitude=_field(self.amplitude), offset=_field(self.offset), t0=float(self.t0))
        shape, (a, c) = _arrays(self.amplitude, self.offset)
        _set(self, _shape=shape, _before=c, _after=c + a, _zero=np.zeros(shape) if shape else 0.0)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t0,)

    def __call__(self, t):
        if _is_scalar(t):
            return _copy(self._after if t >= self.t0 else self._before)
        return np.where(self._grid(t) >= self.t0, self._after, self._before)

    def derivatives(self, t):
        v = self(t)
        if _is_scalar(t):
            return v, _copy(self._zero), _copy(self._zero)
        return v, np.zeros_like(v), np.zeros_like(v)

    def affine(self, t: float):
        """Value and slope on the affine piece that starts at or before ``t``."""
        return (self._after if t >= self.t0 else self._before), 0.0

    def constants(self, t):
        return np.atleast_1d(self(t)).astype(float)

    def symbolic(self, t, c):
        return c, 0 * c, 0 * c


@dataclass(frozen=True)
class Ramp(Reference):
    """``r(t) = offset + slope (t - t0)`` for ``t >= t0`` (s), else ``offset``.

    Parameters
    ----------
    slope : float or sequence
        Rate after ``t0``, units per second (per joint).
    t0 : float
        Start of the ramp, s.
    offset : float or sequence
        Value before the ramp.
    """

    slope: float | tuple[float, ...]
    t0: float = 0.0
    offset: float | tuple[float, ...] = 0.0

    traceable: ClassVar[bool] = True

    def __post_init__(self):
        _set(self, slope=_field(self.slope), offset=_field(self.offset), t0=float(self.t0))
        shape, (k, c) = _arrays(self.slope, self.offset)
        _set(self, _shape=shape, _k=k, _c=c, _zero=np.zeros(shape) if shape else 0.0)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t0,)

    def __call__(self, t):
        tt = self._grid(t)
        return self._out(t, np.where(tt >= self.t0, self._c + self._k * (tt - self.t0), self._c))

    def derivatives(self, t):
        tt = self._grid(t)
        on = tt >= self.t0
        v = np.where(on, self._c + self._k * (tt - self.t0), self._c)
        rate = np.where(on, self._k, 0.0)
        return self._out(t, v), self._out(t, rate), self._out(t, np.zeros_like(v))

    def affine(self, t: float):
        """Value and slope on the affine piece that starts at or before ``t``."""
        if t >= self.t0:
            return self._c + self._k * (t - self.t0), _copy(self._k)
        return _copy(self._c), _copy(self._zero)

    def constants(self, t):
        return np.array([1.0 if t >= self.t0 else 0.0])

    def symbolic(self, t, c):
        on = c[0]
        return self._c + on * self._k * (t - self.t0), on * self._k, 0 * on * self._k


@dataclass(frozen=True)
class Sinusoid(Reference):
    """``r(t) = offset + amplitude sin(omega_rad_s t + phase)``.

    Parameters
    ----------
    amplitude : float or sequence
        Amplitude (per joint).
    omega_rad_s : float or sequence
        Angular frequency, rad/s.
    phase : float or sequence
        Phase at ``t = 0``, rad.
    offset : float or sequence
        Mean value.
    """

    amplitude: float | tuple[float, ...]
    omega_rad_s: float | tuple[float, ...]
    phase: float | tuple[float, ...] = 0.0
    offset: float | tuple[float, ...] = 0.0

    traceable: ClassVar[bool] = True

    def __post_init__(self):
        f = {k: _field(getattr(self, k)) for k in ("amplitude", "omega_rad_s", "phase", "offset")}
        _set(self, **f)
        shape, (a, w, p, c) = _arrays(*f.values())
        _set(self, _shape=shape, _a=a, _w=w, _p=p, _c=c)

    def __call__(self, t):
        return self._out(t, self._c + self._a * np.sin(self._w * self._grid(t) + self._p))

    def derivatives(self, t):
        if _is_scalar(t) and self._shape:
            return self._terms(float(t))
        r = self._terms(self._grid(t))
        return tuple(self._out(t, v) for v in r)

    def _terms(self, t):
        a, w, c = self._a, self._w, self._c
        ph = w * t + self._p
        return c + a * np.sin(ph), a * w * np.cos(ph), -a * w * w * np.sin(ph)

    def constants(self, t):
        return np.zeros(0)

    def symbolic(self, t, c):
        return self._terms(t)


@dataclass(frozen=True)
class Waypoints(Reference):
    """A chain of 7th-order rest-to-rest moves through ``waypoints``, move ``i`` taking ``durations[i]``
    s from ``t0`` on; equal consecutive waypoints give a dwell. Holds the end points outside.

    A pick-and-place: ``Waypoints([qa, qb, qb, qa], [1.5, 1.0, 1.5])``. Each move is
    ``w_i + (w_{i+1} - w_i) s(tau)``, ``s = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7``: zero velocity,
    acceleration and jerk at both ends.

    Parameters
    ----------
    waypoints : sequence
        Positions (floats, or one sequence per waypoint over the joints).
    durations : sequence of float
        ``len(waypoints) - 1`` move durations, s, all positive.
    t0 : float
        Start of the first move, s.
    """

    waypoints: tuple
    durations: tuple[float, ...]
    t0: float = 0.0

    traceable: ClassVar[bool] = True

    def __post_init__(self):
        wp = tuple(_field(w) for w in self.waypoints)
        dur = tuple(float(d) for d in self.durations)
        if len(dur) != len(wp) - 1 or any(d <= 0 for d in dur):
            raise ValueError("need len(durations) == len(waypoints) - 1, all durations > 0")
        _set(self, waypoints=wp, durations=dur, t0=float(self.t0))
        shape, w = _arrays(*wp)
        edges = self.t0 + np.concatenate([[0.0], np.cumsum(dur)])
        _set(self, _shape=shape, _wp=w, _edges=[float(e) for e in edges])
        _set(self, _steps=[w[i + 1] - w[i] for i in range(len(dur))], _zero=np.zeros(shape) if shape else 0.0)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(self._edges)

    def _segment(self, t: float) -> int:
        return min(bisect.bisect_right(self._edges, t) - 1, len(self.durations) - 1)

    def derivatives(self, t):
        e, wp, z = self._edges, self._wp, self._zero
        if _is_scalar(t):
            if t <= e[0]:
                return _copy(wp[0]), _copy(z), _copy(z)
            if t >= e[-1]:
                return _copy(wp[-1]), _copy(z), _copy(z)
            i = self._segment(t)
            d, T = self._steps[i], self.durations[i]
            s, ds, dds = _poly7((t - e[i]) / T)
            return wp[i] + s * d, (ds / T) * d, (dds / (T * T)) * d
        t = np.asarray(t, float)
        i = np.clip(np.searchsorted(e, t, side="right") - 1, 0, len(self.durations) - 1)
        T = np.asarray(self.durations)[i]
        s, ds, dds = _poly7((t - np.asarray(e)[i]) / T)
        W, D = np.asarray(wp)[i], np.asarray(self._steps)[i]
        held_lo, held_hi = t <= e[0], t >= e[-1]
        if self._shape:
            s, ds, dds, T = s[..., None], ds[..., None], dds[..., None], T[..., None]
            held_lo, held_hi = held_lo[..., None], held_hi[..., None]
        held = held_lo | held_hi
        value = np.where(held_lo, wp[0], np.where(held_hi, wp[-1], W + s * D))
        return value, np.where(held, z, (ds / T) * D), np.where(held, z, (dds / (T * T)) * D)

    def constants(self, t):
        # [start (n), move (n), segment start, segment duration]
        e = self._edges
        if t <= e[0] or t >= e[-1]:  # held: no move
            w = np.atleast_1d(self._wp[0] if t <= e[0] else self._wp[-1])
            return np.concatenate([w, 0 * w, [0.0, 1.0]])
        i = self._segment(t)
        return np.concatenate(
            [np.atleast_1d(self._wp[i]), np.atleast_1d(self._steps[i]), [e[i], self.durations[i]]]
        )

    def symbolic(self, t, c):
        n = (len(c) - 2) // 2
        T = c[2 * n + 1]
        s, ds, dds = _poly7((t - c[2 * n]) / T)
        d = c[n : 2 * n]
        return c[:n] + s * d, (ds / T) * d, (dds / (T * T)) * d


@dataclass(frozen=True)
class PointToPoint(Reference):
    """One rest-to-rest move from ``q0`` to ``q1`` in ``duration`` s starting at ``t0``: the 7th-order
    polynomial of :class:`Waypoints` (zero velocity, acceleration and jerk at both ends); ``q0``
    before, ``q1`` after.

    Parameters
    ----------
    q0, q1 : float or sequence
        Start and end positions (per joint).
    duration : float
        Duration of the move, s.
    t0 : float
        Start of the move, s.
    """

    q0: float | tuple[float, ...]
    q1: float | tuple[float, ...]
    duration: float
    t0: float = 0.0

    traceable: ClassVar[bool] = True

    def __post_init__(self):
        if not self.duration > 0:
            raise ValueError("duration must be positive")
        _set(self, q0=_field(self.q0), q1=_field(self.q1), duration=float(self.duration), t0=float(self.t0))
        move = Waypoints((self.q0, self.q1), (self.duration,), self.t0)
        _set(self, _move=move, _shape=move.shape)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return self._move.breakpoints

    def derivatives(self, t):
        return self._move.derivatives(t)

    def constants(self, t):
        return self._move.constants(t)

    def symbolic(self, t, c):
        return self._move.symbolic(t, c)


@dataclass(frozen=True)
class Tabulated(Reference):
    """Interpolation through the samples ``r`` at the times ``t`` (s), held constant outside the table.

    Right-continuous at the ends, as the other references: from ``t[0]`` on the table's own slope,
    from ``t[-1]`` on at rest.

    Parameters
    ----------
    t : sequence of float
        Strictly increasing sample times, s.
    r : sequence
        Samples: one value per time, or an array of shape ``(len(t), n)`` for ``n`` joints.
    interpolation : {"linear", "cubic"}
        ``"linear"``: piecewise linear (a kink at every sample, zero second derivative);
        ``"cubic"``: scipy's not-a-knot cubic spline (smooth inside the table).
    """

    t: tuple[float, ...]
    r: tuple
    interpolation: str = "linear"

    def __post_init__(self):
        t = tuple(float(v) for v in np.ravel(self.t))
        R = np.asarray(self.r, float)
        R = R if R.ndim == 2 else R.ravel()
        if len(t) != R.shape[0] or len(t) < 1:
            raise ValueError("t and r must have the same non-zero length")
        if np.any(np.diff(t) <= 0):
            raise ValueError("t must be strictly increasing")
        if self.interpolation not in ("linear", "cubic"):
            raise ValueError("interpolation must be 'linear' or 'cubic'")
        if self.interpolation == "cubic" and len(t) < 2:
            raise ValueError("a cubic table needs at least two samples")
        r = tuple(tuple(row) for row in R.tolist()) if R.ndim == 2 else tuple(R.tolist())
        _set(self, t=t, r=r, _shape=R.shape[1:], _T=np.asarray(t), _R=R)
        if self.interpolation == "cubic":
            sp = CubicSpline(self._T, R, axis=0)
            _set(self, _spline=(sp, sp.derivative(1), sp.derivative(2)))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return self.t if self.interpolation == "linear" else (self.t[0], self.t[-1])

    def _linear(self, t):
        if not self._shape:
            return np.interp(t, self.t, self.r)
        return np.stack([np.interp(t, self._T, col) for col in self._R.T], axis=-1)

    def __call__(self, t):
        if self.interpolation == "linear":
            return self._out(t, self._linear(t))
        return self.derivatives(t)[0]

    def derivatives(self, t):
        T, R = self._T, self._R
        if self.interpolation == "cubic" and _is_scalar(t):
            if t < T[0] or t >= T[-1]:
                z = np.zeros(self._shape)
                v = (R[0] if t < T[0] else R[-1]).copy()
                return self._out(t, v), self._out(t, z), self._out(t, z.copy())
            return tuple(self._out(t, f(t)) for f in self._spline)
        tt = np.asarray(t, float)
        if self.interpolation == "cubic":
            lo, held = tt < T[0], (tt < T[0]) | (tt >= T[-1])
            if self._shape:
                lo, held = lo[..., None], held[..., None]
            sp, d1, d2 = self._spline
            v = np.where(held, np.where(lo, R[0], R[-1]), sp(tt))
            return v, np.where(held, 0.0, d1(tt)), np.where(held, 0.0, d2(tt))
        v = self._linear(tt)
        zero = np.zeros_like(v)
        if len(T) < 2:
            return self._out(t, v), self._out(t, zero), self._out(t, zero.copy())
        # the slope of the sample interval [t_k, t_k+1) that holds t; zero outside the table
        k = np.clip(np.searchsorted(T, tt, side="right") - 1, 0, len(T) - 2)
        dt = T[k + 1] - T[k]
        slope = (R[k + 1] - R[k]) / (dt[..., None] if self._shape else dt)
        inside = (tt >= T[0]) & (tt < T[-1])
        rate = np.where(inside[..., None] if self._shape else inside, slope, 0.0)
        return self._out(t, v), self._out(t, rate), self._out(t, zero)
