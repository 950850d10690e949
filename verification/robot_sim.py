"""Simulation of multi-joint nonlinear robots: rigid-body dynamics, sticking Coulomb friction, stiff
parasitic actuator/sensor blocks, torque saturation, continuous or sampled (ZOH + delay) controllers.

Integrators (strategies passed as ``solver=``): :class:`Cvodes`, CasADi's CVODES on the loop built
symbolically (exact Jacobians), the default where the loop traces; :class:`ScipyImplicit`, scipy's
``Radau`` (Radau IIA, order 5) or ``BDF`` on the Python right-hand side with a finite-difference
Jacobian reused across restarts, the general fallback and the tight-tolerance reference. Both are driven
piece by piece between ZOH updates, reference kinks and friction events. Coulomb friction is an exact hybrid
model, not a smoothing: every joint is either *sliding* (friction ``level * sign`` with the sign fixed
for the mode, so the right-hand side is smooth) or *stuck* (``qd_j = qdd_j = 0`` exactly, friction
torque equal to whatever holds it). Mode switches are terminal events, located as ``solve_ivp`` does
(sign change over a step, ``brentq`` on the step's dense output); the integration restarts in the new
mode:

* a sliding joint whose velocity crosses zero is checked for sticking;
* a stuck joint breaks away when the holding torque, computed from the constrained dynamics
  ``M qdd = tau - bias - f`` with ``qdd_j = 0`` for the stuck joints and the others free, exceeds
  its level.

When several joints are at zero velocity the new mode is found by enumerating stuck / sliding(+) /
sliding(-) for each of them and taking the first consistent assignment (stuck joints within their
level, sliding joints accelerating in their sliding direction), preferring the assignment closest to
the event that triggered it. Kang, Horowitz & Leitmann, "Robust Deterministic Control for Robotic
Manipulators with Uncertainties" (the SCARA, parasitic dynamics, mu*) and Nikolic & Milivojevic,
"Application of Pseudo-Derivative Feedback in Industrial Robots Controllers" (DC-motor joints,
saturation, gravity) are the two users this is built for.

Plant protocol (duck-typed): ``robot.n_joints``, ``robot.mass_matrix(q)`` (SPD, N·m·s²/rad),
``robot.bias_torque(q, qd)`` (Coriolis/centrifugal + gravity + viscous, N·m), ``robot.coulomb``
(Coulomb level per joint, N·m); the dynamics are ``M(q) qdd = tau - bias(q, qd) - f_coulomb``.
"""

from __future__ import annotations

import bisect
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal
from scipy.integrate import BDF, Radau
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

__all__ = [
    "Cvodes",
    "Reference",
    "RobotSolution",
    "ScipyImplicit",
    "point_to_point_reference",
    "sequence_reference",
    "simulate_robot",
    "sinusoid_reference",
    "siso_state_space",
    "step_reference",
    "tabulated_reference",
]


# ----------------------------------------------------------------------------------------------
# References
# ----------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------
# Parasitic SISO blocks
# ----------------------------------------------------------------------------------------------


def _char_omega(eigs) -> float:
    mag = np.abs(np.asarray(eigs))
    mag = mag[mag > 0]
    return float(np.exp(np.mean(np.log(mag)))) if mag.size else 1.0


def _split_roots(r):
    """Complex roots (upper half-plane representatives, by magnitude) and real roots (by magnitude)."""
    r = np.asarray(r, complex).ravel()
    is_real = np.abs(r.imag) <= 1e-9 * np.maximum(1.0, np.abs(r))
    cplx = sorted(r[~is_real & (r.imag > 0)], key=abs)
    real = sorted(r[is_real].real, key=abs)
    return list(cplx), list(real)


def _section(poles, zeros):
    """One real section ``prod(s - zeros) / prod(s - poles)`` (order 1 or 2) with a normal or
    triangular ``A`` (companion forms of stiff blocks spoil Radau's error estimate), ``C`` and ``D``
    fitted to the numerator, states scaled uniformly to O(input)."""
    if len(poles) == 1:
        A, B = np.array([[poles[0].real]]), np.array([[1.0]])
    else:
        # [[sigma, r], [-w^2/r, sigma]] tends to a controllable Jordan block as w -> 0, so nearly
        # repeated real poles (a polynomial's triple root splits by ~eps^(1/3)) stay well conditioned
        p1, p2 = complex(poles[0]), complex(poles[1])
        r = float(np.sqrt(abs(p1 * p2))) or 1.0
        if abs(p1.imag) > 0:
            A = np.array([[p1.real, r], [-(p1.imag**2) / r, p1.real]])
        else:
            A = np.array([[p1.real, r], [0.0, p2.real]])
        B = np.array([[0.0], [1.0]])
    k = A.shape[0]
    den = np.real(np.poly(np.linalg.eigvals(A)))
    num = np.real(np.poly(zeros)) if len(zeros) else np.array([1.0])
    wn = _char_omega(np.linalg.eigvals(A))
    n0, d0 = np.polyval(num, 0.0), np.polyval(den, 0.0)
    if abs(n0) > 1e-9 * np.max(np.abs(num)) * max(1.0, wn) ** len(zeros) and d0 != 0.0:
        num = num * (d0 / n0)
    else:
        num = num / abs(np.polyval(num, 1j * wn) / np.polyval(den, 1j * wn))
    num = np.concatenate([np.zeros(k + 1 - num.size), num])
    D = num[0] / den[0]
    rem = num - D * den
    # C (sI - A)^{-1} B = rem(s) / den(s): linear in C, fitted at k points on the circle |s| = wn
    pts = wn * np.exp(1j * np.linspace(0.3, 2.8, k))
    G = np.array([np.linalg.solve(s * np.eye(k) - A, B).ravel() for s in pts])
    rhs = np.array([np.polyval(rem, s) / np.polyval(den, s) for s in pts])
    C = np.linalg.lstsq(np.vstack([G.real, G.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    g = np.max(np.abs(np.linalg.solve(1j * wn * np.eye(k) - A, B)))
    return A, B / g, C.reshape(1, k) * g, float(D)


def _cascade_from_zpk(z, p, k):
    """Real state space of ``k prod(s - z) / prod(s - p)`` as a series of first- and second-order
    sections: a companion form of a 10th-order sensor with 1e4 rad/s poles has coefficients near
    1e40, and even a well-scaled one makes Radau crawl."""
    pc, pr = _split_roots(p)
    zc, zr = _split_roots(z)
    if len(z) > len(p):
        raise ValueError("improper transfer function (more zeros than poles)")
    secs = [[[c, np.conj(c)], []] for c in pc]
    for s in secs:
        if zc:
            c = zc.pop(0)
            s[1] = [c, np.conj(c)]
    while zc:  # complex zeros left over: put them on a pair of real poles
        c = zc.pop(0)
        secs.append([[pr.pop(0), pr.pop(0)], [c, np.conj(c)]])
    secs += [[[r], []] for r in pr]
    for s in secs:
        while len(s[1]) < len(s[0]) and zr:
            s[1].append(zr.pop(0))
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = 1.0
    for poles, zeros in secs:
        a, b, c, d = _section(poles, zeros)
        na = A.shape[0]
        A = np.block([[A, np.zeros((na, a.shape[0]))], [b @ C, a]])
        B = np.vstack([B, b * D])
        C = np.hstack([d * C, c])
        D = d * D
    # overall gain: match k prod(s - z)/prod(s - p) at one frequency
    w0 = _char_omega(p) if len(p) else 1.0
    s0 = 1j * w0 * 0.37
    want = k * np.prod(s0 - np.asarray(z, complex)) / np.prod(s0 - np.asarray(p, complex))
    have = (C @ np.linalg.solve(s0 * np.eye(A.shape[0]) - A, B)).item() + D if A.size else D
    ratio = np.real(want / have)
    return A, B, C * ratio, D * ratio


def _ss_to_zpk(A, B, C, D):
    """Poles, transmission zeros (finite generalised eigenvalues) and gain of a SISO state space."""
    n = A.shape[0]
    p = np.linalg.eigvals(A) if n else np.zeros(0)
    if n == 0:
        return np.zeros(0), p, float(D.item())
    M = np.block([[A, B], [C, D]])
    N = np.zeros((n + 1, n + 1))
    N[:n, :n] = np.eye(n)
    ev = linalg.eigvals(M, N)
    z = ev[np.isfinite(ev) & (np.abs(ev) < 1e12 * max(1.0, np.max(np.abs(p))))]
    s0 = 0.37j * _char_omega(p)
    g = (C @ np.linalg.solve(s0 * np.eye(n) - A, B)).item() + D.item()
    k = np.real(g * np.prod(s0 - p) / np.prod(s0 - z))
    return z, p, float(k)


def siso_state_space(block, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Continuous SISO block as ``(A, B, C, D)`` with ``B`` of shape ``(n, 1)``, ``C`` ``(1, n)``.

    ``block`` may be ``None`` (unit gain, no states), ``(A, B, C, D)``, ``(num, den)`` polynomial
    coefficients (highest power first), ``(zeros, poles, gain)``, or a python-control ``StateSpace``
    or ``TransferFunction``. Every block is re-realised from its poles and zeros as a cascade of
    first/second-order sections with states scaled to O(input): companion forms of stiff high-order
    blocks are ill-conditioned and make Radau crawl. Only the input/output behaviour is kept (the
    simulator starts these states in steady state). ``scale`` multiplies every time constant:
    ``G(s) -> G(scale * s)``, i.e. ``A/scale, B/scale``.
    """
    if scale <= 0:
        raise ValueError("parasitic_scale must be > 0")
    if block is None:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0
    if hasattr(block, "A") and hasattr(block, "B"):
        _check_continuous(block)
        block = (block.A, block.B, block.C, block.D)
    elif hasattr(block, "num") and hasattr(block, "den"):
        _check_continuous(block)
        block = (block.num[0][0], block.den[0][0])
    if len(block) == 4:
        A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in block)
        n = A.shape[0] if A.size else 0
        zpk = _ss_to_zpk(A.reshape(n, n), B.reshape(n, 1), C.reshape(1, n), D.reshape(1, 1))
    elif len(block) == 3:
        zpk = (
            np.atleast_1d(np.asarray(block[0], complex)),
            np.atleast_1d(np.asarray(block[1], complex)),
            float(block[2]),
        )
    elif len(block) == 2:
        num, den = (np.atleast_1d(np.squeeze(np.asarray(x, float))) for x in block)
        zpk = signal.tf2zpk(num, den)
    else:
        raise TypeError(f"cannot interpret {block!r} as a SISO LTI block")
    A, B, C, D = _cascade_from_zpk(*zpk)
    if A.size and np.max(np.linalg.eigvals(A).real) >= 0:
        raise ValueError("parasitic blocks must be asymptotically stable")
    return A / scale, B / scale, C, float(D)


def _check_continuous(sys):
    dt = getattr(sys, "dt", 0)
    if dt not in (0, None):
        raise ValueError("parasitic blocks must be continuous-time")
    if getattr(sys, "ninputs", 1) != 1 or getattr(sys, "noutputs", 1) != 1:
        raise ValueError("parasitic blocks must be SISO")


@dataclass(frozen=True)
class _Bank:
    """``n`` SISO blocks stacked block-diagonally: ``dx = A x + B v``, ``y = C x + D * v``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def steady_state(self, v: np.ndarray) -> np.ndarray:
        if self.n_states == 0:
            return np.zeros(0)
        try:
            return np.linalg.solve(self.A, -self.B @ v)
        except np.linalg.LinAlgError:
            return np.zeros(self.n_states)


def _bank(blocks, n: int, scale: float) -> _Bank:
    if blocks is None:
        blocks = [None] * n
    if len(blocks) != n:
        raise ValueError(f"need one parasitic block per joint ({n}), got {len(blocks)}")
    ss = [siso_state_space(b, scale) for b in blocks]
    sizes = [a.shape[0] for a, *_ in ss]
    N = sum(sizes)
    A, B, C = np.zeros((N, N)), np.zeros((N, n)), np.zeros((n, N))
    D = np.zeros(n)
    o = 0
    for i, (a, b, c, d) in enumerate(ss):
        k = sizes[i]
        A[o : o + k, o : o + k] = a
        B[o : o + k, i] = b.ravel()
        C[i, o : o + k] = c.ravel()
        D[i] = d
        o += k
    return _Bank(A, B, C, D)


# ----------------------------------------------------------------------------------------------
# Result
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotSolution:
    """Simulated closed loop. Arrays have one row per output time, one column per joint.

    Attributes
    ----------
    t : (N,) s. Without ``output_dt`` the solver's steps; a time appears twice at a restart
        (left and right limits: ZOH updates, friction mode switches).
    q, qd : rad, rad/s, true joint positions and velocities.
    tau : N·m, joint torque applied (after actuator, saturation and disturbance).
    u : controller command (actuator input units; N·m when there is no actuator block).
    q_meas, qd_meas : sensor outputs.
    ref, ref_qd : desired position and velocity.
    friction : N·m, Coulomb friction torque acting (``M qdd = tau - bias - friction``).
    stuck : bool, joint stuck by friction.
    stats : solver (``"casadi.cvodes"``, ``"scipy.integrate.Radau"``), solver_choice, method_note,
        success, message, diverged, t_diverged, diverged_reason, n_events (friction mode switches),
        n_stick_intervals, n_segments, nfev, njev, nlu, wall_time_s; with CVODES also symbolic (what
        traced), integrator_calls, nsteps.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    q_meas: np.ndarray
    qd_meas: np.ndarray
    ref: np.ndarray
    ref_qd: np.ndarray
    friction: np.ndarray
    stuck: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def diverged(self) -> bool:
        return bool(self.stats.get("diverged", False))

    @property
    def t_diverged(self) -> float | None:
        return self.stats.get("t_diverged")

    def tracking_error(self, measured: bool = False) -> np.ndarray:
        """``q_d - q`` (rad), or ``q_d - q_meas`` with ``measured=True`` (the paper's plots)."""
        return self.ref - (self.q_meas if measured else self.q)

    def max_abs_error(self, t_from: float = 0.0, measured: bool = False) -> np.ndarray:
        """Per-joint max |tracking error| (rad) over ``t >= t_from``."""
        e = self.tracking_error(measured)[self.t >= t_from]
        return np.max(np.abs(e), axis=0) if e.size else np.full(self.q.shape[1], np.nan)

    def plot(self):
        """Positions with references, tracking errors and torques per joint; returns the Figure."""
        import matplotlib.pyplot as plt

        n = self.q.shape[1]
        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
        for i in range(n):
            (line,) = ax[0].plot(self.t, self.q[:, i], label=f"q{i + 1}")
            ax[0].plot(self.t, self.ref[:, i], "--", color=line.get_color(), label=f"q{i + 1} desired")
            ax[1].plot(self.t, self.tracking_error()[:, i], label=f"e{i + 1}")
            ax[2].plot(self.t, self.tau[:, i], label=f"tau{i + 1}")
        if self.diverged:
            for a in ax:
                a.axvline(self.t_diverged, color="r", lw=0.8)
        ax[0].set_ylabel("position (rad)")
        ax[1].set_ylabel("q_d - q (rad)")
        ax[2].set_ylabel("torque (N·m)")
        ax[2].set_xlabel("t (s)")
        for a in ax:
            a.legend(loc="best", fontsize="small")
            a.grid(True, alpha=0.3)
        fig.suptitle(f"{self.stats.get('solver', '')}: {self.stats.get('message', '')}", fontsize="small")
        fig.tight_layout()
        return fig


# ----------------------------------------------------------------------------------------------
# Closed loop
# ----------------------------------------------------------------------------------------------

_STUCK, _SLIDE_POS, _SLIDE_NEG = 0, 1, -1


def _solve_spd(M, r):
    """``M^{-1} r`` for the small SPD mass matrix (closed form for 1 and 2 joints: LAPACK call overhead
    dominates the right-hand side otherwise)."""
    n = r.shape[0]
    if n == 1:
        return r / M[0, 0]
    if n == 2:
        a, b, c, d = M[0, 0], M[0, 1], M[1, 0], M[1, 1]
        det = a * d - b * c
        return np.array([(d * r[0] - b * r[1]) / det, (a * r[1] - c * r[0]) / det])
    return np.linalg.solve(M, r)


class _Loop:
    """Right-hand side, signals and mode logic of one closed loop (internal, mutable)."""

    def __init__(self, robot, controller, reference, act, psen, vsen, torque_limit, disturbance, levels):
        self.robot = robot
        self.ctrl = controller
        self.ref = reference
        self.n = n = int(robot.n_joints)
        self.act, self.psen, self.vsen = act, psen, vsen
        self.sampled = hasattr(controller, "T")
        self.nc = 0 if self.sampled else int(getattr(controller, "n_states", 0))
        o = 2 * n
        self.sa = slice(o, o + act.n_states)
        o += act.n_states
        self.sp = slice(o, o + psen.n_states)
        o += psen.n_states
        self.sv = slice(o, o + vsen.n_states)
        o += vsen.n_states
        self.sc = slice(o, o + self.nc)
        self.N = o + self.nc
        self.tlim = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (n,))
        self.dist = disturbance
        self.levels = levels
        self.has_friction = levels > 0
        # mode: per joint +1 / -1 sliding direction, 0 stuck (only where level > 0)
        self.mode = np.ones(n, int)
        self.u_hold = np.zeros(n)
        self.t_cap = np.inf

    def ref_at(self, t):
        # a piece ending at a reference breakpoint sees the left limit there (a step applies after)
        return self.ref(min(t, self.t_cap))

    # -- signals ---------------------------------------------------------------------------------
    def set_robot(self, robot, levels):
        self.robot, self.levels, self.has_friction = robot, levels, levels > 0
        self.mode = self._mode

    @property
    def mode(self) -> np.ndarray:
        return self._mode

    @mode.setter
    def mode(self, value):
        # mode changes only at events: precompute what the right-hand side needs
        self._mode = np.asarray(value, int).copy()
        self._masks = self._friction_pattern(self._mode)

    def _friction_pattern(self, mode):
        stuck = (mode == _STUCK) & self.has_friction
        f_slide = np.where(stuck, 0.0, self.levels * mode)
        free = ~stuck
        return stuck, f_slide, free, bool(stuck.any()), np.ix_(free, free), np.ix_(stuck, free)

    def measure(self, y):
        n = self.n
        q, qd = y[:n], y[n : 2 * n]
        qm = self.psen.C @ y[self.sp] + self.psen.D * q if self.psen.n_states else self.psen.D * q
        qdm = self.vsen.C @ y[self.sv] + self.vsen.D * qd if self.vsen.n_states else self.vsen.D * qd
        return qm, qdm

    def command(self, t, y, qm, qdm, ref):
        if self.sampled:
            return self.u_hold
        return np.asarray(self.ctrl.output(t, y[self.sc], qm, qdm, ref), float).reshape(self.n)

    def torque(self, t, y, u):
        tau = self.act.C @ y[self.sa] + self.act.D * u if self.act.n_states else self.act.D * u
        if self.tlim is not None:
            tau = np.clip(tau, -self.tlim, self.tlim)
        if self.dist is not None:
            tau = tau + np.asarray(self.dist(t), float)
        return tau

    def accel(self, q, qd, tau, mode=None):
        """Joint accelerations and friction torques for ``mode`` (stuck joints: holding torque)."""
        stuck, f_slide, free, any_stuck, ff, sf = (
            self._masks if mode is None else self._friction_pattern(mode)
        )
        M = np.asarray(self.robot.mass_matrix(q), float)
        r = tau - np.asarray(self.robot.bias_torque(q, qd), float)
        if not any_stuck:
            return _solve_spd(M, r - f_slide), f_slide, stuck
        qdd = np.zeros(self.n)
        f = f_slide.copy()
        if free.any():
            qdd[free] = _solve_spd(M[ff], (r - f)[free])
        f[stuck] = r[stuck] - M[sf] @ qdd[free]
        return qdd, f, stuck

    def rhs(self, t, y):
        n = self.n
        q, qd = y[:n], y[n : 2 * n]
        qm, qdm = self.measure(y)
        ref = None if self.sampled else self.ref_at(t)
        u = self.command(t, y, qm, qdm, ref)
        tau = self.torque(t, y, u)
        qdd, _, stuck = self.accel(q, qd, tau)
        dy = np.empty(self.N)
        dy[:n] = qd
        if self._masks[3]:
            dy[:n][stuck] = 0.0
        dy[n : 2 * n] = qdd
        if self.act.n_states:
            dy[self.sa] = self.act.A @ y[self.sa] + self.act.B @ u
        if self.psen.n_states:
            dy[self.sp] = self.psen.A @ y[self.sp] + self.psen.B @ q
        if self.vsen.n_states:
            dy[self.sv] = self.vsen.A @ y[self.sv] + self.vsen.B @ qd
        if self.nc:
            dy[self.sc] = np.asarray(self.ctrl.derivative(t, y[self.sc], qm, qdm, ref), float)
        return dy

    def signals(self, t, y):
        n = self.n
        qm, qdm = self.measure(y)
        ref = self.ref_at(t)
        u = self.command(t, y, qm, qdm, None if self.sampled else ref)
        tau = self.torque(t, y, u)
        _, f, stuck = self.accel(y[:n], y[n : 2 * n], tau)
        return u.copy(), tau, qm, qdm, ref[0], ref[1], f, stuck

    def holding(self, t, y, mode):
        n = self.n
        qm, qdm = self.measure(y)
        ref = None if self.sampled else self.ref_at(t)
        tau = self.torque(t, y, self.command(t, y, qm, qdm, ref))
        return self.accel(y[:n], y[n : 2 * n], tau, mode)

    # -- mode logic ------------------------------------------------------------------------------
    def decide_mode(self, t, y, zero_vel: np.ndarray, breaking: dict[int, int]):
        """New mode for joints with zero velocity (``zero_vel``); ``breaking`` maps joints whose
        breakaway event fired to their preferred sliding direction. Returns the mode or None."""
        n = self.n
        cand = [j for j in range(n) if zero_vel[j] and self.has_friction[j]]
        base = self.mode.copy()
        if not cand:
            return base
        opts = []
        for j in cand:
            if j in breaking:
                s = breaking[j]
                opts.append((s, -s, _STUCK))
            else:
                opts.append((_STUCK, _SLIDE_POS, _SLIDE_NEG))
        M = np.asarray(self.robot.mass_matrix(y[:n]), float)
        a_tol = 1e-9 * self.levels / np.diag(M)
        combos = sorted(itertools.product(*[range(3)] * len(cand)), key=sum)
        for combo in combos:
            mode = base.copy()
            for j, k in zip(cand, combo, strict=True):
                mode[j] = opts[cand.index(j)][k]
            qdd, f, _ = self.holding(t, y, mode)
            ok = True
            for j in cand:
                if mode[j] == _STUCK:
                    ok &= abs(f[j]) <= self.levels[j] * (1.0 + 1e-12)
                else:
                    ok &= mode[j] * qdd[j] >= (-a_tol[j] if j in breaking else 0.0)
            if ok:
                return mode
        return None

    def events(self):
        """Terminal events for the current mode: ``(function, kind, joint, direction)``."""
        evs = []
        n = self.n
        for j in range(n):
            if not self.has_friction[j]:
                continue
            if self.mode[j] == _STUCK:
                for s in (1, -1):

                    def brk(t, y, j=j, s=s):
                        _, f, _ = self.holding(t, y, self.mode)
                        return s * f[j] - self.levels[j]

                    brk.terminal, brk.direction = True, 1
                    evs.append((brk, "breakaway", j, s))
            else:
                s = int(self.mode[j])

                def zc(t, y, j=j, s=s):
                    return s * y[n + j]

                zc.terminal, zc.direction = True, -1
                evs.append((zc, "zero_velocity", j, s))
        return evs


# ----------------------------------------------------------------------------------------------
# Integration strategies
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScipyImplicit:
    """scipy's implicit stiff stepper, ``"Radau"`` (Radau IIA, order 5) or ``"BDF"``, on the Python
    right-hand side with a finite-difference Jacobian; events by sign change and ``brentq`` on the dense
    output. Works for any plant, controller and reference; the tight-tolerance reference in the tests.
    """

    method: str = "Radau"

    def __post_init__(self):
        if self.method not in ("Radau", "BDF"):
            raise ValueError("method must be an implicit stiff method: 'Radau' or 'BDF'")

    @property
    def name(self) -> str:
        return f"scipy.integrate.{self.method}"


@dataclass(frozen=True)
class Cvodes:
    """CasADi's CVODES (SUNDIALS variable-order BDF) on the loop built symbolically, exact Jacobian by AD.

    The robot's ``mass_matrix``/``bias_torque``, a continuous controller's ``output``/``derivative``,
    the reference and the disturbance are traced with CasADi symbols (plain numpy arithmetic traces;
    each trace is checked against the numeric function). What does not trace runs as a numeric CasADi
    callback with finite-difference derivatives (``stats["symbolic"]`` says which). Integration restarts
    at every ZOH instant, reference kink and friction mode change; inside a piece the event functions
    are scanned every ``scan_dt`` s (and between scan points by the curvature of three), and a crossing
    is located by re-integrating the bracketing scan interval on 16 points, down to ``event_tol`` s.
    ``max_step`` of :func:`simulate_robot` does not apply (CVODES sizes its own steps). CVODES gets
    ``tolerance_factor`` times the tolerances asked for: its local error test is looser than Radau
    IIA's, and 1e-3 gives errors like Radau's at the same nominal rtol (BDF's cost grows slowly with
    accuracy). BDF is weak on lightly damped oscillations (an unstable loop ringing): there it costs
    about what Radau does.
    """

    scan_dt: float = 5e-4
    event_tol: float = 1e-12
    max_num_steps: int = 50_000
    tolerance_factor: float = 1e-3

    name = "casadi.cvodes"


def _sx_vector(x, n: int):
    """CasADi column from an SX/MX/DM, or from a numpy array of CasADi scalars and numbers."""
    import casadi as ca

    if isinstance(x, ca.SX | ca.MX | ca.DM):
        return ca.reshape(x, n, 1)
    arr = np.asarray(x, dtype=object).ravel()
    if arr.size != n:
        raise ValueError(f"expected {n} values, got {arr.size}")
    return ca.vertcat(*[a if isinstance(a, ca.SX) else ca.SX(float(a)) for a in arr])


def _sx_matrix(x, n: int):
    import casadi as ca

    if isinstance(x, ca.SX | ca.MX | ca.DM):
        return ca.reshape(x, n, n)
    arr = np.asarray(x, dtype=object).reshape(n, n)
    return ca.vertcat(*[ca.horzcat(*[_sx_vector(arr[i, j : j + 1], 1) for j in range(n)]) for i in range(n)])


def _scalars(x) -> np.ndarray:
    """An SX column as a numpy object array of SX scalars: what numpy code receives when traced."""
    return np.array([x[i] for i in range(x.shape[0])], dtype=object)


def _close(a, b) -> bool:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    return a.shape == b.shape and bool(np.all(np.isfinite(a))) and bool(np.allclose(a, b, 0, 1e-9 * scale))


def _trace(name, fun, shapes_in, shape_out_fns, probes):
    """``fun`` (numpy code) evaluated on CasADi SX symbols, as a Function; None if it does not trace or
    the traced function disagrees with ``fun`` at the ``probes`` (lists of numeric arguments)."""
    import warnings

    import casadi as ca

    syms = [ca.SX.sym(f"a{i}", k) for i, k in enumerate(shapes_in)]
    try:
        with warnings.catch_warnings():  # casadi's notice about numpy functions on casadi values
            warnings.simplefilter("ignore")
            out = fun(*[_scalars(s) if s.shape[0] else np.zeros(0) for s in syms])
        out = out if isinstance(out, tuple) else (out,)
        exprs = [conv(o) for conv, o in zip(shape_out_fns, out, strict=True)]
        f = ca.Function(name, syms, exprs)
        for args in probes:
            num = fun(*[np.asarray(a, float) for a in args])
            num = num if isinstance(num, tuple) else (num,)
            got = f(*args)
            got = got if isinstance(got, tuple) else (got,)
            if not all(_close(np.array(g), x) for g, x in zip(got, num, strict=True)):
                return None
        return f
    except Exception:  # anything numpy-specific (float casts, in-place buffers, branches on values)
        return None


def _callback(name, fun, shapes_in, shapes_out):
    """A numeric CasADi function calling ``fun`` (numpy in, numpy out), derivatives by finite differences."""
    import casadi as ca

    class _Numeric(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(name, {"enable_fd": True, "fd_method": "central"})

        def get_n_in(self):
            return len(shapes_in)

        def get_n_out(self):
            return len(shapes_out)

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(shapes_in[i], 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(*shapes_out[i])

        def eval(self, arg):
            out = fun(*[np.array(a, float).ravel() for a in arg])
            out = out if isinstance(out, tuple) else (out,)
            return [
                ca.DM(np.asarray(o, float).reshape(s, order="C"))
                for o, s in zip(out, shapes_out, strict=True)
            ]

    return _Numeric()


class _CasadiLoop:
    """The closed loop of one robot as CasADi functions of the normalised piece time ``s`` in [0, 1]
    (``t = t_a + L s``), the state and the piece parameters ``p = [u_hold, stuck, f_slide, dir, t_a, L,
    reference constants]``; CVODES integrators on grids of 1, 2, 4, ... points, made on demand."""

    def __init__(self, loop, robot, reference, opts: Cvodes, rtol, atol, bounds, need_ref: bool, y0, t0):
        import casadi as ca

        n, N = loop.n, loop.N
        self.loop, self.n, self.N, self.opts = loop, n, N, opts
        self.rtol, self.atol = rtol, atol
        self.need_ref = need_ref
        self.keep = []  # callbacks must outlive the functions that call them
        notes = {}
        q0, qd0 = y0[:n], y0[n : 2 * n]
        probes_q = [[q0, qd0], [q0 + 0.3, qd0 - 0.7]]
        rb = _trace(
            "robot",
            lambda q, qd: (robot.mass_matrix(q), robot.bias_torque(q, qd)),
            [n, n],
            [lambda m: _sx_matrix(m, n), lambda b: _sx_vector(b, n)],
            probes_q,
        )
        notes["robot"] = "traced" if rb is not None else "callback"
        if rb is None:
            rb = _callback(
                "robot",
                lambda q, qd: (robot.mass_matrix(q), robot.bias_torque(q, qd)),
                [n, n],
                [(n, n), (n, 1)],
            )
            self.keep.append(rb)
        # reference: symbolic piece (constants as parameters) or a numeric callback of t
        nref = 0
        rf = None
        if need_ref:
            sym, const = getattr(reference, "symbolic", None), getattr(reference, "constants", None)
            if sym is not None and const is not None:
                nref = int(np.size(const(t0)))
                rf = _trace(
                    "reference",
                    lambda t, c: tuple(sym(t[0], c)),
                    [1, nref],
                    [lambda v: _sx_vector(v, n)] * 3,
                    [],
                )
                for tt in (t0, t0 + 0.37 * (1 + abs(t0))):  # the traced piece against the numbers
                    if rf is not None and not all(
                        _close(np.array(a), b)
                        for a, b in zip(rf([tt], const(tt)), reference(tt), strict=True)
                    ):
                        rf = None
                self.const = const
            if rf is None:
                nref = 0
                self.const = lambda t: np.zeros(0)
                rf = _callback("reference", lambda t, c: reference(float(t[0])), [1, 0], [(n, 1)] * 3)
                self.keep.append(rf)
                notes["reference"] = "callback"
            else:
                notes["reference"] = "traced"
        else:
            self.const = lambda t: np.zeros(0)
        self.nref = nref
        nc = loop.nc
        ctrl = loop.ctrl
        cf = None
        if not loop.sampled:
            ref0 = reference(t0)
            xc0 = y0[loop.sc]
            qm0, qdm0 = loop.measure(y0)

            def cfun(t, xc, qm, qdm, r0, r1, r2):
                tt = t[0]
                ref = (r0, r1, r2)
                return ctrl.output(tt, xc, qm, qdm, ref), ctrl.derivative(tt, xc, qm, qdm, ref)

            probes = [[[t0], xc0, qm0, qdm0, *ref0], [[t0 + 0.1], xc0 + 0.01, qm0 + 0.2, qdm0 - 0.3, *ref0]]
            cf = _trace(
                "controller",
                cfun,
                [1, nc, n, n, n, n, n],
                [lambda v: _sx_vector(v, n), lambda v: _sx_vector(v, nc)],
                probes,
            )
            notes["controller"] = "traced" if cf is not None else "callback"
            if cf is None:
                cf = _callback("controller", cfun, [1, nc, n, n, n, n, n], [(n, 1), (nc, 1)])
                self.keep.append(cf)
        df = None
        if loop.dist is not None:
            df = _trace("disturbance", lambda t: loop.dist(t[0]), [1], [lambda v: _sx_vector(v, n)], [[[t0]]])
            notes["disturbance"] = "traced" if df is not None else "callback"
            if df is None:
                df = _callback("disturbance", lambda t: loop.dist(float(t[0])), [1], [(n, 1)])
                self.keep.append(df)
        self.notes = notes
        X = ca.MX if self.keep else ca.SX
        s = X.sym("s")
        y = X.sym("y", N)
        self.np_ = 4 * n + 2 + nref
        p = X.sym("p", self.np_)
        u_hold, stuck, fslide, direc = p[:n], p[n : 2 * n], p[2 * n : 3 * n], p[3 * n : 4 * n]
        t_a, L, cref = p[4 * n], p[4 * n + 1], p[4 * n + 2 :]
        t = t_a + L * s
        q, qd = y[:n], y[n : 2 * n]

        def dm(a):
            return ca.DM(np.asarray(a, float))

        def bank_out(bank, x, v):
            return (dm(bank.C) @ x + dm(bank.D) * v) if bank.n_states else dm(bank.D) * v

        xa, xp, xv = y[loop.sa], y[loop.sp], y[loop.sv]
        qm, qdm = bank_out(loop.psen, xp, q), bank_out(loop.vsen, xv, qd)
        ref = rf(t, cref) if need_ref else None
        if loop.sampled:
            u, dxc = u_hold, X(0, 1)
        else:
            u, dxc = cf(t, y[loop.sc], qm, qdm, *ref)
        tau = bank_out(loop.act, xa, u)
        if loop.tlim is not None:
            lim = dm(loop.tlim)
            tau = ca.fmin(ca.fmax(tau, -lim), lim)
        if df is not None:
            tau = tau + df(t)
        M, bias = rb(q, qd)
        free = 1 - stuck
        G = M @ ca.diag(free) + ca.diag(stuck)
        w = ca.solve(G, tau - bias - free * fslide)
        qdd = free * w
        fric = stuck * w + free * fslide
        parts = [free * qd, qdd]
        for bank, x, v in ((loop.act, xa, u), (loop.psen, xp, q), (loop.vsen, xv, qd)):
            if bank.n_states:
                parts.append(dm(bank.A) @ x + dm(bank.B) @ v)
        if nc:
            parts.append(dxc)
        ode = L * ca.vertcat(*parts)
        levels = dm(loop.levels)
        q_bound, qd_bound, error_bound = bounds
        div = ca.fmin(q_bound - ca.mmax(ca.fabs(q)), (qd_bound - ca.mmax(ca.fabs(qd))) * q_bound / qd_bound)
        if error_bound is not None:
            div = ca.fmin(div, (error_bound - ca.mmax(ca.fabs(ref[0] - q))) * q_bound / error_bound)
        zero = ca.vertcat(direc * qd, levels - fric, levels + fric, div)
        self.dae = {"t": s, "x": y, "p": p, "ode": ode}
        self.indicators = ca.Function("zero", [s, y, p], [zero])
        refs = [ref[0], ref[1]] if need_ref else []
        self.signals_fn = ca.Function("signals", [s, y, p], [u, tau, qm, qdm, fric, *refs])
        self._integrators: dict[int, object] = {}
        self._maps: dict[int, object] = {}
        self.counts = {"nsteps": 0, "nfevals": 0, "njevals": 0, "nlinsetups": 0, "calls": 0}

    def integrator(self, m: int):
        """CVODES over s in [0, 1] with outputs at k/m, k = 1..m."""
        F = self._integrators.get(m)
        if F is None:
            import casadi as ca

            o = self.opts
            F = ca.integrator(
                f"piece{m}",
                "cvodes",
                self.dae,
                0.0,
                [k / m for k in range(1, m + 1)],
                {
                    "abstol": self.atol * o.tolerance_factor,
                    "reltol": self.rtol * o.tolerance_factor,
                    "max_num_steps": o.max_num_steps,
                    "disable_internal_warnings": True,
                },
            )
            self._integrators[m] = F
        return F

    def signals(self, t: np.ndarray, Y: np.ndarray, P: np.ndarray, reference) -> list[np.ndarray]:
        """The recorded signals (rows: u, tau, q_meas, qd_meas, ref, ref_qd, friction, stuck) at times
        ``t`` for states ``Y`` (N, k) and piece parameters ``P`` (np, k)."""
        n = self.n
        P = P.copy()
        P[4 * n], P[4 * n + 1] = t, 1.0  # s = 0: t = t_a
        out = [np.array(o) for o in self.signals_fn.map(Y.shape[1])(np.zeros((1, Y.shape[1])), Y, P)]
        if not self.need_ref:
            r = [reference(float(tt)) for tt in t]
            out += [
                np.array([x[0] for x in r]).T.reshape(n, -1),
                np.array([x[1] for x in r]).T.reshape(n, -1),
            ]
        u, tau, qm, qdm, f, r0, r1 = out
        return [u, tau, qm, qdm, r0, r1, f, P[n : 2 * n] > 0.5]

    def params(self, t_a: float, L: float) -> np.ndarray:
        lp = self.loop
        stuck, f_slide = lp._masks[0], lp._masks[1]
        c = self.const(t_a + 0.5 * L) if self.need_ref else np.zeros(0)
        return np.concatenate([lp.u_hold, stuck.astype(float), f_slide, lp.mode.astype(float), [t_a, L], c])

    def run(self, m: int, y0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """States at the m grid points of the piece, (N, m); a stuck joint exactly where it stuck."""
        F = self.integrator(m)
        xf = np.array(F(x0=y0, p=p)["xf"]).reshape(self.N, m)
        n = self.n
        stuck = np.flatnonzero(p[n : 2 * n] > 0.5)
        if stuck.size:  # its derivatives are zero; CVODES's corrector leaves round-off of 1e-27 or so
            xf[stuck] = y0[stuck, None]
            xf[n + stuck] = 0.0
        st = F.stats()
        for k in ("nsteps", "nfevals", "njevals", "nlinsetups"):
            self.counts[k] += int(st.get(k, 0) or 0)
        self.counts["calls"] += 1
        return xf

    def zero(self, s: np.ndarray, Y: np.ndarray, p: np.ndarray) -> np.ndarray:
        f = self._maps.get(Y.shape[1])
        if f is None:
            f = self._maps[Y.shape[1]] = self.indicators.map(Y.shape[1])
        return np.array(f(s.reshape(1, -1), Y, p))


def _indicator_rows(loop, evs) -> list[int]:
    """Row of :attr:`_CasadiLoop.indicators` for each Python event of ``loop.events()``, then divergence."""
    n = loop.n
    rows = []
    for _, kind, j, s in evs:
        rows.append(j if kind == "zero_velocity" else (n + j if s > 0 else 2 * n + j))
    return rows + [3 * n]


def _first_crossing(Z: np.ndarray) -> int | None:
    """Index k >= 1 of the first grid interval (k-1, k] in which a row falls to or below zero (from >= 0),
    or in which three positive values bend below zero (a parabola through them); None."""
    down = (Z[:, :-1] >= 0) & (Z[:, 1:] <= 0)
    k_cross = int(np.argmax(down.any(axis=0))) + 1 if down.any() else None
    if Z.shape[1] >= 3:
        g0, g1, g2 = Z[:, :-2], Z[:, 1:-1], Z[:, 2:]
        curv = g0 - 2 * g1 + g2
        with np.errstate(divide="ignore", invalid="ignore"):
            vmin = g1 - (g2 - g0) ** 2 / (8 * curv)
            vert = (g0 - g2) / (2 * curv)  # vertex in units of the spacing from the middle point
        dip = (g0 > 0) & (g1 > 0) & (g2 > 0) & (curv > 0) & (np.abs(vert) <= 1) & (vmin < 0)
        if dip.any():
            k_dip = int(np.argmax(dip.any(axis=0))) + 1  # the interval left of the middle point
            k_cross = k_dip if k_cross is None else min(k_cross, k_dip)
    return k_cross


def _integrate_piece_cvodes(cl: _CasadiLoop, t0, t1, y0, evs, on_point, out_times=None):
    """Integrate ``[t0, t1]`` until ``t1`` or the first event of ``evs`` (or divergence); returns what
    :func:`_integrate_piece` returns. ``on_point(t, y, p, t_out)`` sees every scan point reached (``p``
    the piece parameters; ``t_out`` the output time it is, or None). With ``out_times`` the span is cut
    so that the output times in ``[t0, t1)`` are scan points: one call up to the first, then calls over
    2^j output intervals (each CVODES restart costs accuracy, so not one call per output)."""
    c0 = dict(cl.counts)
    span = 1024 * cl.opts.scan_dt  # per call: a diverging loop is caught before it overflows
    segs = [(t0, t1, None)]
    if out_times is not None:
        tol = 1e-12 * max(1.0, abs(t1))
        outs = out_times[(out_times >= t0 - tol) & (out_times < t1 - tol)]
        if outs.size and abs(outs[0] - t0) <= tol:
            on_point(float(outs[0]), y0, cl.params(t0, t1 - t0), float(outs[0]))
            outs = outs[1:]
        if outs.size:
            segs = [(t0, outs[0], outs[:1])]
            i = 0
            c_max = max(1, int(span / max(outs[1] - outs[0], 1e-300))) if len(outs) > 1 else 1
            while i < len(outs) - 1:
                c = min(1 << int(np.log2(len(outs) - 1 - i)), 1 << int(np.log2(c_max)))
                segs.append((outs[i], outs[i + c], outs[i + 1 : i + c + 1]))
                i += c
            segs.append((outs[-1], t1, None))
    y = y0
    while segs:
        ta, tb, o = segs.pop(0)
        if o is None and tb - ta > span:
            segs.insert(0, (ta + span, tb, None))
            tb = ta + span
        res = _scan_cvodes(cl, float(ta), float(tb), y, evs, on_point, o)
        if res[0] == "retry":  # CVODES gave up (a blow-up past a bound, say): halve the span
            if o is None or len(o) == 1:
                mid = 0.5 * (ta + tb)
                segs[:0] = [(ta, mid, None), (mid, tb, o)]
            else:
                h = len(o) // 2
                segs[:0] = [(ta, o[h - 1], o[:h]), (o[h - 1], tb, o[h:])]
            continue
        if res[0] != "finished":
            return res[:6] + (_diff(cl, c0),)
        y = res[2]
    return "finished", t1, y, [], None, None, _diff(cl, c0)


def _scan_cvodes(cl: _CasadiLoop, t0, t1, y0, evs, on_point, outs):
    """One CVODES call over ``[t0, t1]`` on a scan grid, then the event search; ``outs``: output times
    ending at ``t1``, equally spaced (every r-th scan point)."""
    rows = _indicator_rows(cl.loop, evs)
    L = t1 - t0
    c = 1 if outs is None else len(outs)
    r = 1
    while L / (c * r) > cl.opts.scan_dt and c * r < 8192:
        r *= 2
    m = c * r
    p = cl.params(t0, L)

    def failed(exc, t, y):
        return f"failed: {str(exc).splitlines()[0][:200]}", t, y.copy(), [], None, None, None

    try:
        Y = cl.run(m, y0, p)
    except RuntimeError as exc:
        if L > cl.opts.scan_dt / 16:
            return "retry", t0, y0, [], None, None, None
        return failed(exc, t0, y0)
    s = np.arange(m + 1) / m
    YY = np.hstack([y0[:, None], Y])
    Z = cl.zero(s, YY, p)[rows]
    done = 0  # scan points handed to on_point

    def emit(upto):
        nonlocal done
        for i in range(done + 1, upto + 1):
            on_point(t0 + L * s[i], YY[:, i], p, None if outs is None or i % r else float(outs[i // r - 1]))
        done = max(done, upto)

    while True:
        k = _first_crossing(Z[:, done:])
        if k is None:
            emit(m)
            return "finished", t1, Y[:, -1].copy(), [], None, None, None
        k += done
        emit(k - 1)
        # zoom on the bracketing interval (or the two around a dip) with 16 points, to event_tol
        dip = not (Z[:, k] <= 0).any()
        a, ya, b = s[k - 1], YY[:, k - 1], s[min(k + 1, m)] if dip else s[k]
        clean = False
        while True:
            sub = np.linspace(a, b, 17)
            pz = p.copy()
            pz[4 * cl.n], pz[4 * cl.n + 1] = t0 + L * a, L * (b - a)
            try:
                Ys = np.hstack([ya[:, None], cl.run(16, ya, pz)])
            except RuntimeError as exc:
                return failed(exc, t0 + L * a, ya)
            Zs = cl.zero(np.linspace(0.0, 1.0, 17), Ys, pz)[rows]
            j = _first_crossing(Zs)
            if j is None:
                clean = True
                break
            if not (Zs[:, j] <= 0).any():  # a dip: zoom on its two intervals
                a, ya, b = sub[j - 1], Ys[:, j - 1], sub[min(j + 1, 16)]
                continue
            a, ya, b, yb = sub[j - 1], Ys[:, j - 1], sub[j], Ys[:, j]
            if L * (b - a) <= cl.opts.event_tol * max(1.0, abs(t0 + L * b)):
                break
        if clean:  # the dip stays above zero: the first call's points stand; scan on past it
            emit(min(k + 1, m) if dip else k)
            continue
        fired = [i for i in range(len(rows)) if Zs[i, j - 1] >= 0 and Zs[i, j] <= 0]
        t_ev = t0 + L * b
        on_point(t_ev, yb, p, None)
        return "event", t_ev, yb.copy(), fired, None, None, None


def _diff(cl, c0):
    return tuple(cl.counts[k] - c0[k] for k in ("nfevals", "njevals", "nlinsetups"))


_EPS = np.finfo(float).eps


def _crossed(g_old: float, g_new: float, direction: int) -> bool:
    """solve_ivp's rule: a sign change (or a touch of zero) in the event's direction."""
    up = g_old <= 0 <= g_new
    down = g_old >= 0 >= g_new
    return up if direction > 0 else down if direction < 0 else up or down


def _integrate_piece(loop, method_cls, t0, t1, y0, events, *, rtol, atol, h0, max_step, J0, on_step):
    """Integrate ``loop.rhs`` on ``[t0, t1]`` until ``t1`` or the first terminal event.

    Drives scipy's ``Radau``/``BDF`` stepper directly (rather than ``solve_ivp``) so that a restart
    after a ZOH update keeps the step size and the Jacobian of the previous piece. Events are located
    as ``solve_ivp`` does: sign change over an accepted step, then ``brentq`` on the step's dense
    output. ``on_step(t_old, t_new, y_new, get_dense)`` records output.

    Returns ``(status, t_end, y_end, fired, h_next, J, counts)``; status is ``"finished"``, ``"event"``
    or ``"failed: <message>"``.
    """
    state = {"J0": J0, "nfd": 0}

    def jac(t, y):
        if state["J0"] is not None:  # reuse the previous piece's Jacobian for the first Newton solve
            J, state["J0"] = state["J0"], None
            return J
        f0 = loop.rhs(t, y)
        h = np.sqrt(_EPS) * np.maximum(np.abs(y), 1.0)
        J = np.empty((y.size, y.size))
        for j in range(y.size):
            yj = y.copy()
            yj[j] += h[j]
            J[:, j] = (loop.rhs(t, yj) - f0) / h[j]
        state["nfd"] += y.size + 1
        return J

    solver = method_cls(loop.rhs, t0, y0, t1, rtol=rtol, atol=atol, first_step=h0, max_step=max_step, jac=jac)
    g_old = [ev(t0, y0) for ev, _ in events]
    status, fired, t_end, y_end = "finished", [], t1, None
    h_next = h0
    while solver.status == "running":
        t_old, h_before = solver.t, solver.h_abs
        msg = solver.step()
        if solver.status == "failed":
            status, t_end, y_end = f"failed: {msg}", solver.t, solver.y.copy()
            break
        t_new, y_new = solver.t, solver.y
        g_new = [ev(t_new, y_new) for ev, _ in events]
        active = [i for i, (ev, d) in enumerate(events) if _crossed(g_old[i], g_new[i], d)]
        dense = None
        if active:
            dense = solver.dense_output()
            roots = {}
            for i in active:
                ev = events[i][0]
                roots[i] = brentq(
                    lambda s, ev=ev, d=dense: ev(s, d(s)), t_old, t_new, xtol=4 * _EPS, rtol=4 * _EPS
                )
            t_ev = min(roots.values())
            fired = [i for i, r in roots.items() if r <= t_ev + 4 * _EPS * max(1.0, abs(t_ev))]
            status, t_end, y_end = "event", t_ev, dense(t_ev)
            on_step(t_old, t_ev, y_end, lambda d=dense: d)
            h_next = max(h_before, t_ev - t_old)
            break
        on_step(t_old, t_new, y_new, solver.dense_output)
        g_old = g_new
        # a step clipped to t1 says nothing about the next step size; keep the one before it
        h_next = h_before if solver.status == "finished" else solver.h_abs
        y_end = y_new.copy()
    if y_end is None:
        y_end = solver.y.copy()
        t_end = solver.t
    counts = (solver.nfev + state["nfd"], solver.njev, solver.nlu)
    return status, float(t_end), y_end, fired, h_next, getattr(solver, "J", None), counts


def _divergence_event(loop, q_bound, qd_bound, error_bound):
    n = loop.n

    def div(t, y):
        g_qd = (qd_bound - np.max(np.abs(y[n : 2 * n]))) * q_bound / qd_bound
        g = min(q_bound - np.max(np.abs(y[:n])), g_qd)
        if error_bound is not None:
            e = np.max(np.abs(loop.ref_at(t)[0] - y[:n]))
            g = min(g, (error_bound - e) * q_bound / error_bound)
        return g

    div.terminal, div.direction = True, -1
    return div


def simulate_robot(
    robot,
    controller,
    reference,
    t_final: float,
    *,
    actuator=None,
    position_sensor=None,
    velocity_sensor=None,
    torque_limit=None,
    computational_delay: float = 0.0,
    q0=None,
    qd0=None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    output_dt: float | None = None,
    friction: bool = True,
    parasitic_scale: float = 1.0,
    disturbance: Callable[[float], np.ndarray] | None = None,
    robot_schedule: Sequence[tuple[float, object]] = (),
    q_bound: float = 1e3,
    qd_bound: float = 1e4,
    error_bound: float | None = None,
    solver: Cvodes | ScipyImplicit | None = None,
    method: str | None = None,
    max_step: float = np.inf,
    max_events: int = 100_000,
) -> RobotSolution:
    """Simulate a robot in closed loop with a continuous or sampled controller.

    Parameters
    ----------
    robot : object
        Plant protocol (module docstring).
    controller : object
        Continuous: ``n_states``, ``derivative(t, xc, q_meas, qd_meas, ref) -> (n_states,)``,
        ``output(t, xc, q_meas, qd_meas, ref) -> (n,)``, where ``ref = (q_d, qd_d, qdd_d)``; its
        state starts at ``controller.initial_state()`` if it has one, else zeros.
        Sampled (has ``T``, s): ``initial_state()``, ``step(state, q_meas, qd_meas, ref_k) -> (u,
        next_state)``; the sample at ``kT`` is applied from ``kT + computational_delay`` with ZOH
        (zero command before the first application).
    reference : callable
        ``t -> (q_d, qd_d, qdd_d)``; a :class:`Reference` also tells its breakpoints.
    t_final : float
        End time, s.
    actuator, position_sensor, velocity_sensor : list, optional
        One SISO block per joint (see :func:`siso_state_space`; ``None`` entries are unit gains):
        command -> torque, q_i -> measured q_i, qd_i -> measured qd_i. States start in steady state
        (sensors at ``q0``, ``qd0``; actuators at the initial command).
    torque_limit : float or (n,) array, optional
        ``|tau_i|`` saturation after the actuator, N·m.
    computational_delay : float
        Sampled controllers only, in ``[0, T)``, s.
    q0, qd0 : (n,) arrays
        Initial joint state (default: ``reference(0)[0]`` and zeros).
    rtol, atol : float
        Solver tolerances (``atol`` on every state; parasitic states are scaled to O(their input)).
        :class:`Cvodes` passes them times its ``tolerance_factor``: at equal nominal tolerances CVODES's
        errors are far above Radau IIA's.
    output_dt : float, optional
        Uniform output grid (dense output); default: the solver's own steps (CVODES: its scan points).
    friction : bool
        ``False`` drops the Coulomb friction (viscous stays in ``bias_torque``).
    parasitic_scale : float
        Multiplies every parasitic time constant (mu / 7.55e-4 for the SCARA).
    disturbance : callable, optional
        ``t -> (n,)`` torque added to the joint torque, N·m.
    robot_schedule : sequence of (t_switch, robot)
        From ``t_switch`` on, use ``robot`` (e.g. a payload picked up); ``q``, ``qd`` continuous.
    q_bound, qd_bound, error_bound : float
        Divergence: stop with ``stats["diverged"] = True`` at the first time ``max|q| = q_bound``
        (rad), ``max|qd| = qd_bound`` (rad/s) or, if given, ``max|q_d - q| = error_bound`` (rad),
        located by event root-finding; solver failure also counts as divergence.
    solver : Cvodes or ScipyImplicit, optional
        Integration strategy. Default: :class:`Cvodes` when the whole loop traces symbolically (robot,
        controller, reference, disturbance; ``stats["symbolic"]``), else ``ScipyImplicit("Radau")``
        (``stats["solver_choice"]`` says why).
    method : {"Radau", "BDF"}, optional
        Shorthand for ``solver=ScipyImplicit(method)``. Radau restarts better (BDF drops to order 1 at
        every restart).
    max_step : float
        Largest solver step, s (scipy strategies).
    max_events : int
        Stop (``success=False``) after this many friction mode switches (chattering guard).

    Returns
    -------
    RobotSolution
    """
    wall0 = time.perf_counter()
    if method is not None:
        if solver is not None:
            raise ValueError("give either solver= or method=, not both")
        solver = ScipyImplicit(method)
    if solver is not None and not isinstance(solver, Cvodes | ScipyImplicit):
        raise TypeError("solver must be Cvodes() or ScipyImplicit(...)")
    n = int(robot.n_joints)
    schedule = sorted(((float(ts), r) for ts, r in robot_schedule), key=lambda x: x[0])
    for _, r in schedule:
        if int(r.n_joints) != n:
            raise ValueError("robot_schedule robots must have the same number of joints")
    sampled = hasattr(controller, "T")
    if sampled:
        T = float(controller.T)
        if not 0.0 <= computational_delay < T:
            raise ValueError("computational_delay must be in [0, T)")
    elif computational_delay != 0.0:
        raise ValueError("computational_delay needs a sampled controller (one with T)")

    def levels_of(r):
        c = np.broadcast_to(np.asarray(getattr(r, "coulomb", 0.0), float), (n,)).copy()
        if np.any(c < 0):
            raise ValueError("Coulomb levels must be >= 0")
        return c if friction else np.zeros(n)

    act = _bank(actuator, n, parasitic_scale)
    psen = _bank(position_sensor, n, parasitic_scale)
    vsen = _bank(velocity_sensor, n, parasitic_scale)
    loop = _Loop(robot, controller, reference, act, psen, vsen, torque_limit, disturbance, levels_of(robot))

    ref0 = reference(0.0)
    q = np.asarray(ref0[0] if q0 is None else q0, float).reshape(n).copy()
    qd = np.zeros(n) if qd0 is None else np.asarray(qd0, float).reshape(n).copy()
    y = np.zeros(loop.N)
    y[:n], y[n : 2 * n] = q, qd
    y[loop.sp] = psen.steady_state(q)
    y[loop.sv] = vsen.steady_state(qd)
    if sampled:
        xk = controller.initial_state()
    elif loop.nc:
        init = getattr(controller, "initial_state", None)
        y[loop.sc] = np.asarray(init(), float) if init else 0.0
    if not sampled:
        qm, qdm = loop.measure(y)
        y[loop.sa] = act.steady_state(loop.command(0.0, y, qm, qdm, ref0))

    # break times: samples and delayed applications (sampled) or reference kinks, robot switches
    marks: list[tuple[float, str]] = [(t_final, "end")]
    if sampled:
        k_last = int(np.floor(t_final / T + 1e-9))
        for k in range(k_last + 1):
            marks.append((k * T, "sample"))
            if computational_delay > 0 and k * T + computational_delay < t_final:
                marks.append((k * T + computational_delay, "apply"))
    else:
        marks += [(float(b), "ref") for b in getattr(reference, "breakpoints", ()) if 0 < b < t_final]
    marks += [(ts, "robot") for ts, _ in schedule if 0 < ts < t_final]
    for ts, r in schedule:
        if ts <= 0:
            loop.set_robot(r, levels_of(r))

    # strategy: CVODES on the symbolic loop where it traces (or when asked for), else scipy's Radau
    need_ref = not sampled or error_bound is not None
    cas_cache: dict[int, _CasadiLoop] = {}
    cv_opts = solver if isinstance(solver, Cvodes) else Cvodes()

    def cas_for(r) -> _CasadiLoop:
        cl = cas_cache.get(id(r))
        if cl is None:
            bounds = (q_bound, qd_bound, error_bound)
            cl = cas_cache[id(r)] = _CasadiLoop(
                loop, r, reference, cv_opts, rtol, atol, bounds, need_ref, y, 0.0
            )
        return cl

    choice = "given"
    if solver is None:
        notes = cas_for(loop.robot).notes
        untraced = [k for k, v in notes.items() if v != "traced"]
        solver = ScipyImplicit("Radau") if untraced else cv_opts
        choice = f"default: scipy Radau ({', '.join(untraced)} not traceable)" if untraced else "default"
    use_cas = isinstance(solver, Cvodes)
    if use_cas:
        if sampled and need_ref:  # the error bound reads the reference inside the pieces
            marks += [(float(b), "ref") for b in getattr(reference, "breakpoints", ()) if 0 < b < t_final]
    order = {"sample": 1, "apply": 0, "robot": 0, "ref": 0, "end": 2}
    marks = sorted(set(marks), key=lambda m: (m[0], order[m[1]]))

    stats = dict(
        solver=solver.name,
        solver_choice=choice,
        method_note=(
            "CVODES (CasADi) on the symbolic loop, exact Jacobian; restarts at ZOH updates, reference kinks "
            "and friction events (scan every scan_dt, crossing located by re-integration to event_tol)"
            if use_cas
            else "implicit stiff stepper (scipy Radau/BDF) driven piecewise between ZOH updates and friction "
            "events (sign change + brentq on dense output); finite-difference Jacobian reused across restarts"
        ),
        success=True,
        message="completed",
        diverged=False,
        t_diverged=None,
        diverged_reason=None,
        n_events=0,
        n_stick_intervals=0,
        n_segments=0,
        nfev=0,
        njev=0,
        nlu=0,
    )
    rec_t, rec_y, rec_sig = [], [], []
    grid = None if output_dt is None else np.arange(0.0, t_final + 0.5 * output_dt, output_dt)
    grid_pos = 0

    rec_cas: list[tuple[_CasadiLoop, np.ndarray]] = []  # signals computed at the end, in one batch

    def record(ts, ys, p=None):
        for tt, yy in zip(ts, ys.T, strict=True):
            rec_t.append(float(tt))
            rec_y.append(yy.copy())
            if use_cas:
                cl = cas_for(loop.robot)
                rec_cas.append((cl, cl.params(float(tt), 1e-9) if p is None else p))
            else:
                rec_sig.append(loop.signals(tt, yy))

    def set_mode(new_mode, y_):
        old_stuck = (loop.mode == _STUCK) & loop.has_friction
        new_stuck = (new_mode == _STUCK) & loop.has_friction
        stats["n_stick_intervals"] += int(np.sum(new_stuck & ~old_stuck))
        loop.mode = new_mode
        y_[n : 2 * n][new_stuck] = 0.0

    def recheck(t_, y_, zero_vel, breaking):
        """New friction mode after an event or a jump of the torque; False when none is consistent."""
        new_mode = loop.decide_mode(t_, y_, zero_vel, breaking)
        if new_mode is None:
            stats.update(success=False, message=f"no consistent friction mode at t={t_:.9g}")
            return False
        if not np.array_equal(new_mode, loop.mode):
            stats["n_events"] += 1
            set_mode(new_mode, y_)
        return True

    def velocity_mode(qd_):
        return np.where(qd_ < 0, _SLIDE_NEG, _SLIDE_POS).astype(int)

    loop.mode = velocity_mode(qd)
    ok = recheck(0.0, y, (qd == 0.0) & loop.has_friction, {})
    stats["n_events"] = 0
    first_step = None
    J_cache, same_mode, zero_length = None, False, 0
    jumped = False
    eig_act = np.abs(np.linalg.eigvals(act.A)) if act.n_states else np.zeros(1)
    t_fast = 1.0 / np.max(eig_act) if np.max(eig_act) > 0 else np.inf
    solver_cls = None if use_cas else {"Radau": Radau, "BDF": BDF}[solver.method]
    div_event = _divergence_event(loop, q_bound, qd_bound, error_bound)

    def on_point(t_, y_, p_, t_out):  # CVODES: scan points without an output grid, else the grid points
        if grid is None:
            record([t_], y_[:, None], p_)
        elif t_out is not None:
            record([t_out], y_[:, None], p_)

    def on_step(t_old, t_new, y_new, get_dense):
        nonlocal grid_pos
        if grid is None:
            record([t_new], y_new[:, None])
            return
        hi = int(np.searchsorted(grid, t_new, side="left"))
        if hi > grid_pos:
            record(grid[grid_pos:hi], get_dense()(grid[grid_pos:hi]))
            grid_pos = hi

    pending = None
    t = 0.0
    done = not ok
    if grid is None:
        record([0.0], y[:, None])

    for t_mark, kind in marks:
        loop.t_cap = np.nextafter(t_mark, -np.inf) if kind == "ref" else np.inf
        while t < t_mark and not done:
            evs = loop.events()
            funcs = [(e[0], e[0].direction) for e in evs] + [(div_event, -1)]
            h0 = None if first_step is None else min(first_step, t_mark - t)
            if jumped and h0 is not None:
                # a command jump excites the actuator's fast modes: start at its time constant
                # instead of paying for rejected steps (about 25% fewer evaluations, same answer)
                h0 = min(h0, t_fast)
            jumped = False
            J0 = J_cache if same_mode else None
            if use_cas:
                status, t_end, y, fired, first_step, J_cache, counts = _integrate_piece_cvodes(
                    cas_for(loop.robot), t, t_mark, y, evs, on_point, grid
                )
            else:
                status, t_end, y, fired, first_step, J_cache, counts = _integrate_piece(
                    loop,
                    solver_cls,
                    t,
                    t_mark,
                    y,
                    funcs,
                    rtol=rtol,
                    atol=atol,
                    h0=h0,
                    max_step=max_step,
                    J0=J0,
                    on_step=on_step,
                )
            stats["n_segments"] += 1
            for key, c in zip(("nfev", "njev", "nlu"), counts, strict=True):
                stats[key] += int(c)
            if status.startswith("failed"):
                stats.update(success=False, message=f"solver {status}", diverged=True)
                stats.update(t_diverged=t_end, diverged_reason="solver failure")
                done = True
            elif len(funcs) - 1 in fired:
                stats.update(diverged=True, t_diverged=t_end, message="diverged: bound reached")
                stats["diverged_reason"] = "bound on |q|, |qd| or tracking error reached"
                done = True
            zero_length = zero_length + 1 if t_end <= t else 0
            t = t_end
            if done or status == "finished":
                break
            if zero_length > 50:
                stats.update(success=False, message=f"friction mode switches without progress at t={t:.9g}")
                done = True
                break
            same_mode = False
            zero_vel = (loop.mode == _STUCK) & loop.has_friction
            breaking = {}
            for i in fired:
                _, kind_e, j, s = evs[i]
                if kind_e == "zero_velocity":
                    y[n + j] = 0.0
                    zero_vel[j] = True
                else:
                    breaking[j] = s
            n_before = stats["n_events"]
            if not recheck(t, y, zero_vel, breaking):
                done = True
                break
            stats["n_events"] = n_before + 1
            if grid is None:
                record([t], y[:, None])
            if stats["n_events"] >= max_events:
                stats.update(success=False, message=f"stopped after max_events={max_events} mode switches")
                done = True
        if done:
            break
        t = t_mark
        loop.t_cap = np.inf
        if kind == "end":
            break
        if kind == "robot":
            for ts, r in schedule:
                if ts == t_mark:
                    loop.set_robot(r, levels_of(r))
            stuck_now = (loop.mode == _STUCK) & loop.has_friction
            loop.mode = np.where(stuck_now, _STUCK, velocity_mode(y[n : 2 * n]))
        elif kind == "sample":
            qm, qdm = loop.measure(y)
            u_k, xk = controller.step(xk, qm.copy(), qdm.copy(), reference(t_mark))
            u_k = np.asarray(u_k, float).reshape(n).copy()
            if computational_delay == 0.0:
                loop.u_hold = u_k
            else:
                pending = u_k
        elif kind == "apply" and pending is not None:
            loop.u_hold = pending
        jumped = kind in ("sample", "apply", "ref")
        # a jump of the torque can break a stuck joint away at once (its event would start positive)
        zero_vel = ((loop.mode == _STUCK) | (y[n : 2 * n] == 0.0)) & loop.has_friction
        if zero_vel.any() and not recheck(t, y, zero_vel, {}):
            break
        if grid is None:
            record([t], y[:, None])
        same_mode = True
    if use_cas and grid is not None:
        if done or np.any(np.abs(grid - t) <= 1e-12 * max(1.0, t)):
            record([t], y[:, None])  # t_final itself, or the point where the run stopped
    elif grid is not None and (grid_pos < len(grid) and grid[grid_pos] <= t * (1 + 1e-12) or done):
        record([t], y[:, None])  # t_final itself, or the point where the run stopped
    if use_cas and rec_t:
        sig = [np.empty((len(rec_t), n)) for _ in range(8)]
        rt, ry = np.array(rec_t), np.array(rec_y)
        for cl in cas_cache.values():
            idx = np.array([i for i, (c, _) in enumerate(rec_cas) if c is cl], int)
            if idx.size:
                P = np.array([rec_cas[i][1] for i in idx]).T
                for k, v in enumerate(cl.signals(rt[idx], ry[idx].T, P, reference)):
                    sig[k][idx] = v.T
        sig[7] = sig[7].astype(bool)
    else:
        sig = list(zip(*rec_sig, strict=True)) if rec_sig else [[]] * 8
    ys = np.array(rec_y)
    if use_cas:
        stats["symbolic"] = {part: how for cl in cas_cache.values() for part, how in cl.notes.items()}
        stats["integrator_calls"] = sum(cl.counts["calls"] for cl in cas_cache.values())
        stats["nsteps"] = sum(cl.counts["nsteps"] for cl in cas_cache.values())
    stats["wall_time_s"] = time.perf_counter() - wall0
    return RobotSolution(
        t=np.array(rec_t),
        q=ys[:, :n],
        qd=ys[:, n : 2 * n],
        tau=np.array(sig[1]),
        u=np.array(sig[0]),
        q_meas=np.array(sig[2]),
        qd_meas=np.array(sig[3]),
        ref=np.array(sig[4]),
        ref_qd=np.array(sig[5]),
        friction=np.array(sig[6]),
        stuck=np.array(sig[7]),
        stats=stats,
    )
