"""Joint references for the robot simulator: ``t -> (q_d, qd_d, qdd_d)``, breakpoints, symbolic form."""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = [
    "Reference",
    "point_to_point_reference",
    "sequence_reference",
    "sinusoid_reference",
    "step_reference",
    "tabulated_reference",
]


@dataclass(frozen=True)
class Reference:
    """A joint reference ``t -> (q_d, qd_d, qdd_d)`` (rad, rad/s, rad/s²), each of shape ``(n,)``.

    ``breakpoints`` lists times (s) where it is not smooth; the simulator restarts there. ``symbolic``
    (optional, for :class:`Cvodes`): ``symbolic(t, c)`` gives the same three vectors as CasADi
    expressions of the time ``t`` and piece constants ``c``, and ``constants(t)`` the numbers ``c`` of
    the smooth piece that contains ``t``.
    """

    fun: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
    breakpoints: tuple[float, ...] = ()
    symbolic: Callable | None = None
    constants: Callable[[float], np.ndarray] | None = None

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.fun(t)


def step_reference(q0, q1, t_step: float = 0.0) -> Reference:
    """Step from ``q0`` to ``q1`` (rad) at ``t_step`` (s); zero velocity and acceleration."""
    q0 = np.atleast_1d(np.asarray(q0, float))
    q1 = np.atleast_1d(np.asarray(q1, float)) + 0.0 * q0
    zero = np.zeros_like(q1)

    def fun(t):
        return (q1.copy() if t >= t_step else q0.copy()), zero.copy(), zero.copy()

    def symbolic(t, c):
        return c, 0 * c, 0 * c

    def constants(t):
        return q1.copy() if t >= t_step else q0.copy()

    return Reference(fun, (float(t_step),) if t_step > 0 else (), symbolic, constants)


def _poly7(tau: float) -> tuple[float, float, float]:
    """The rest-to-rest 7th-order polynomial s(tau) on [0, 1] and its first two derivatives:
    zero velocity, acceleration and jerk at both ends."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    s = t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3)
    ds = t3 * (140.0 - 420.0 * tau + 420.0 * t2 - 140.0 * t3)
    dds = t2 * (420.0 - 1680.0 * tau + 2100.0 * t2 - 840.0 * t3)
    return s, ds, dds


def sequence_reference(waypoints: Sequence, durations: Sequence[float], t_start: float = 0.0) -> Reference:
    """Chain of 7th-order rest-to-rest moves through ``waypoints`` (rad), segment ``i`` taking
    ``durations[i]`` s; equal consecutive waypoints give a dwell. Holds the end points outside.

    A pick-and-place: ``sequence_reference([qa, qb, qb, qa], [1.5, 1.0, 1.5])``.
    """
    wp = [np.atleast_1d(np.asarray(w, float)) for w in waypoints]
    dur = [float(d) for d in durations]
    if len(dur) != len(wp) - 1 or any(d <= 0 for d in dur):
        raise ValueError("need len(durations) == len(waypoints) - 1, all durations > 0")
    edges = t_start + np.concatenate([[0.0], np.cumsum(dur)])
    edge_list = [float(e) for e in edges]
    steps = [wp[i + 1] - wp[i] for i in range(len(dur))]

    def fun(t):
        if t <= edge_list[0]:
            return wp[0].copy(), np.zeros_like(wp[0]), np.zeros_like(wp[0])
        if t >= edge_list[-1]:
            return wp[-1].copy(), np.zeros_like(wp[0]), np.zeros_like(wp[0])
        i = min(bisect.bisect_right(edge_list, t) - 1, len(dur) - 1)
        d, T = steps[i], dur[i]
        s, ds, dds = _poly7((t - edge_list[i]) / T)
        return wp[i] + s * d, (ds / T) * d, (dds / (T * T)) * d

    n = wp[0].size

    def symbolic(t, c):  # c = [start (n), move (n), segment start, segment duration]
        T = c[2 * n + 1]
        s, ds, dds = _poly7((t - c[2 * n]) / T)
        d = c[n : 2 * n]
        return c[:n] + s * d, (ds / T) * d, (dds / (T * T)) * d

    def constants(t):
        if t <= edge_list[0] or t >= edge_list[-1]:  # held: no move
            w = wp[0] if t <= edge_list[0] else wp[-1]
            return np.concatenate([w, 0 * w, [0.0, 1.0]])
        i = min(bisect.bisect_right(edge_list, t) - 1, len(dur) - 1)
        return np.concatenate([wp[i], steps[i], [edge_list[i], dur[i]]])

    return Reference(fun, tuple(float(e) for e in edges), symbolic, constants)


def point_to_point_reference(q0, q1, duration: float, t_start: float = 0.0) -> Reference:
    """Rest-to-rest move ``q0 -> q1`` (rad) in ``duration`` s with the 7th-order polynomial
    (zero velocity, acceleration and jerk at both ends), starting at ``t_start``."""
    return sequence_reference([q0, q1], [duration], t_start)


def sinusoid_reference(amplitude, omega, offset=0.0, phase=0.0) -> Reference:
    """``q_d = offset + amplitude sin(omega t + phase)`` per joint (rad, rad/s, rad)."""
    a, w, c, p = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(x, float)) for x in (amplitude, omega, offset, phase))
    )
    a, w, c, p = (x.copy() for x in (a, w, c, p))

    def fun(t):
        ph = w * t + p
        return c + a * np.sin(ph), a * w * np.cos(ph), -a * w * w * np.sin(ph)

    def symbolic(t, k):
        import casadi as ca

        ph = ca.DM(w) * t + ca.DM(p)
        return ca.DM(c) + ca.DM(a) * ca.sin(ph), ca.DM(a * w) * ca.cos(ph), -ca.DM(a * w * w) * ca.sin(ph)

    return Reference(fun, (), symbolic, lambda t: np.zeros(0))


def tabulated_reference(t, q) -> Reference:
    """Cubic-spline reference through samples ``q`` (shape ``(len(t), n)``, rad) at times ``t`` (s);
    held constant outside the table."""
    t = np.asarray(t, float)
    q = np.asarray(q, float).reshape(len(t), -1)
    sp = CubicSpline(t, q, axis=0)
    d1, d2 = sp.derivative(1), sp.derivative(2)

    def fun(tt):
        if tt <= t[0] or tt >= t[-1]:
            zero = np.zeros(q.shape[1])
            return (q[0] if tt <= t[0] else q[-1]).copy(), zero, zero.copy()
        return sp(tt), d1(tt), d2(tt)

    return Reference(fun, (float(t[0]), float(t[-1])))
