"""Simulation of multi-joint nonlinear robots: rigid-body dynamics, sticking Coulomb friction, stiff
parasitic actuator/sensor blocks, torque saturation, continuous or sampled (ZOH + delay) controllers.

Integrator: scipy's implicit stiff steppers ``scipy.integrate.Radau`` (Radau IIA, order 5, default) or
``BDF``, driven piece by piece between ZOH updates and friction events, with a finite-difference Jacobian
that is reused across restarts (CasADi is not used). Coulomb friction is an exact hybrid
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
    "Reference",
    "RobotSolution",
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

    ``breakpoints`` lists times (s) where it is not smooth; the simulator restarts there.
    """

    fun: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
    breakpoints: tuple[float, ...] = ()

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.fun(t)


def step_reference(q0, q1, t_step: float = 0.0) -> Reference:
    """Step from ``q0`` to ``q1`` (rad) at ``t_step`` (s); zero velocity and acceleration."""
    q0 = np.atleast_1d(np.asarray(q0, float))
    q1 = np.atleast_1d(np.asarray(q1, float)) + 0.0 * q0
    zero = np.zeros_like(q1)

    def fun(t):
        return (q1.copy() if t >= t_step else q0.copy()), zero.copy(), zero.copy()

    return Reference(fun, (float(t_step),) if t_step > 0 else ())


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

    return Reference(fun, tuple(float(e) for e in edges))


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

    return Reference(fun)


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
    stats : solver (``"scipy.integrate.Radau"``), method_note, success, message, diverged, t_diverged,
        diverged_reason, n_events (friction mode switches), n_stick_intervals, n_segments, nfev, njev,
        nlu, wall_time_s.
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
    method: str = "Radau",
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
    output_dt : float, optional
        Uniform output grid (dense output); default: the solver's own steps.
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
    method : {"Radau", "BDF"}
        Implicit stepper. Radau restarts better (BDF drops to order 1 at every restart).
    max_step : float
        Largest solver step, s.
    max_events : int
        Stop (``success=False``) after this many friction mode switches (chattering guard).

    Returns
    -------
    RobotSolution
    """
    wall0 = time.perf_counter()
    if method not in ("Radau", "BDF"):
        raise ValueError("method must be an implicit stiff method: 'Radau' or 'BDF'")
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
    order = {"sample": 1, "apply": 0, "robot": 0, "ref": 0, "end": 2}
    marks = sorted(set(marks), key=lambda m: (m[0], order[m[1]]))
    for ts, r in schedule:
        if ts <= 0:
            loop.set_robot(r, levels_of(r))

    stats = dict(
        solver=f"scipy.integrate.{method}",
        method_note=(
            "implicit stiff stepper (scipy Radau/BDF) driven piecewise between ZOH updates and friction "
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

    def record(ts, ys):
        for tt, yy in zip(ts, ys.T, strict=True):
            rec_t.append(float(tt))
            rec_y.append(yy.copy())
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
    solver_cls = {"Radau": Radau, "BDF": BDF}[method]
    div_event = _divergence_event(loop, q_bound, qd_bound, error_bound)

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
            status, t_end, y, fired, first_step, J_cache, counts = _integrate_piece(
                loop, solver_cls, t, t_mark, y, funcs, rtol=rtol, atol=atol, h0=h0, max_step=max_step,
                J0=J0, on_step=on_step,
            )  # fmt: skip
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
    if grid is not None and (grid_pos < len(grid) and grid[grid_pos] <= t * (1 + 1e-12) or done):
        record([t], y[:, None])  # t_final itself, or the point where the run stopped
    sig = list(zip(*rec_sig, strict=True)) if rec_sig else [[]] * 8
    ys = np.array(rec_y)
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
