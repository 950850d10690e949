"""Independent bench-record generator for an open-loop PWM staircase: a small geared DC motor behind an
H-bridge that really switches, recorded the way a speed-calibration firmware records it.

It is the "real bench" against which servosynth's averaged PWM models (the mean voltage ``duty x
supply``, the coast-mode correction) are tested, so nothing here imports servosynth: the armature, the
bridge and the stick-slip are written out from the physics (SI units, quantities at the gearbox output
shaft)::

    L di/dt = v - R i - Ke w                 armature (Kt = Ke)
    J dw/dt = Kt i - b w - tau_f             tau_f = F sign(w) sliding; in [-F, F] while stuck
    dth/dt  = w                              for the encoder

    bridge, duty D = |count| / 255, direction sign(count), period 1 / f_pwm:
      on-phase (first D / f_pwm)    v = +Vs sign(count)
      off-phase, decay="slow"       v = 0 (brake: both low sides on; i continuous, may reverse)
      off-phase, decay="fast"       v = -Vs sign(i) while i != 0 (coast: the current freewheels
                                    through the body diodes against the supply); at i = 0 the diodes
                                    block: i stays 0 and the terminals float at v = Ke w

Coulomb friction sticks for real: a shaft at w = 0 stays exactly there while ``|Kt i| <= F`` and breaks
away when ``|Kt i|`` exceeds F (static = kinetic level); a sliding shaft whose w reaches 0 sticks if the
torque can be held, else reverses.

Integration is exact, phase by phase. Between events each phase is a linear ODE with a constant input
(conducting and sliding: the 2x2 armature-shaft system with constant v and friction torque; conducting
and stuck: the armature alone; floating: the shaft alone), solved in closed form (the 2x2 matrix
exponential from its trace and determinant, real, critical or complex eigenvalues alike). Events are
located on those closed forms: the current's and the speed's zero crossings by brentq in brackets where
the function is monotone (its derivative's zeros are known in closed form, so no crossing is stepped
over), a breakaway and a floating shaft's stop analytically. Propagators are cached by (phase kind,
duration), so the thousands of identical PWM phases of a hold cost a few multiplications each.

The recorder (what a firmware staircase logs, one row per step): the command as logged before the
bridge, ``u_k = count_k / 255 * Vs`` (V), held from ``t_k = k T`` to ``t_{k+1}`` with ``T = hold``; and
the speed ``y_k`` measured at ``t_k``, i.e. at the end of the previous hold, as encoder counts over the
last ``window`` seconds times ``2 pi / (cpr window)`` (rad/s), plus optional white noise. The motor
starts at rest, so ``y_0 = 0`` and ``y_{k+1}`` is the speed produced by ``u_k``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

DEFAULT_COUNTS = tuple(range(-255, 256, 8))
# Pololu's magnetic encoder for micro metal gearmotors: 12 counts per motor revolution (both edges of
# both channels) through the 29.86:1 gearbox of the "30:1" motor, counts per output revolution.
POLOLU_CPR = 12 * 29.86


@dataclass(frozen=True)
class Motor:
    """A geared DC motor at its output shaft and the H-bridge that drives it.

    The default is a Pololu 30:1 Micro Metal Gearmotor HPCB 12 V class motor (1100 rpm at 12 V no
    load, 0.75 A stall) on a DRV8833 bridge in coast mode from a 2S LiPo.

    Parameters
    ----------
    Ke : float
        Back-EMF constant, V·s/rad (= the torque constant Kt, N·m/A).
    R : float
        Armature resistance, Ω.
    L : float
        Armature inductance, H.
    tau_m : float
        Mechanical time constant ``J R / (Ke Kt)``, s; it sets J.
    b : float
        Viscous friction, N·m·s/rad.
    friction_v : float
        Coulomb friction as the armature voltage that holds it, V (``F = Kt friction_v / R``).
    Vs : float
        Bridge supply, V.
    f_pwm : float
        PWM frequency, Hz.
    decay : {"fast", "slow"}
        Off-phase of the bridge: "fast" coasts (outputs Hi-Z, diodes freewheel), "slow" brakes.
    """

    Ke: float = 0.1042
    R: float = 16.0
    L: float = 2e-3
    tau_m: float = 0.035
    b: float = 0.0
    friction_v: float = 1.3
    Vs: float = 7.9
    f_pwm: float = 1000.0
    decay: str = "fast"

    def __post_init__(self):
        for name in ("Ke", "R", "L", "tau_m", "Vs", "f_pwm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Motor.{name} must be positive, got {getattr(self, name)!r}")
        if self.b < 0 or self.friction_v < 0:
            raise ValueError("Motor.b and Motor.friction_v must be >= 0")
        if self.decay not in ("fast", "slow"):
            raise ValueError(f"Motor.decay must be 'fast' or 'slow', got {self.decay!r}")

    @property
    def Kt(self) -> float:
        """Torque constant, N·m/A (equal to Ke in SI)."""
        return self.Ke

    @property
    def J(self) -> float:
        """Inertia at the output shaft, kg·m²."""
        return self.tau_m * self.Ke * self.Kt / self.R

    @property
    def F(self) -> float:
        """Coulomb friction level, N·m."""
        return self.Kt * self.friction_v / self.R

    @property
    def gain(self) -> float:
        """No-load speed per volt ``1 / Ke``, rad/s per V."""
        return 1.0 / self.Ke

    @property
    def tau_e(self) -> float:
        """Electrical time constant ``L / R``, s."""
        return self.L / self.R

    @property
    def period(self) -> float:
        """PWM period, s."""
        return 1.0 / self.f_pwm


DEFAULT_MOTOR = Motor()


@dataclass(frozen=True)
class PwmRecord:
    """What the recorder wrote: ``t`` (s), ``u`` (V, before the bridge) and ``y`` (rad/s), one row per
    step boundary; ``u[k]`` is held over ``[t[k], t[k+1])`` and ``y[k+1]`` is the speed it produced."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray

    def write_csv(self, path) -> None:
        """Write the record as CSV with the header ``t,u,y`` (full float precision)."""
        rows = np.column_stack([self.t, self.u, self.y])
        np.savetxt(Path(path), rows, fmt="%.17g", delimiter=",", header="t,u,y", comments="")


def _sign(x: float) -> int:
    return 1 if x > 0 else (-1 if x < 0 else 0)


def _phi12(x: float) -> tuple[float, float]:
    """``(1 - e^-x)/x`` and ``(x - 1 + e^-x)/x^2`` for x >= 0, by their series where the closed forms
    cancel (both -> 1 and 1/2 at x = 0)."""
    if x < 0.5:
        p1 = p2 = 0.0
        term = 1.0  # (-x)^n / (n+1)!, then / (n+2)
        for n in range(30):
            p1 += term
            p2 += term / (n + 2)
            term *= -x / (n + 2)
        return p1, p2
    return -math.expm1(-x) / x, (x + math.expm1(-x)) / (x * x)


class Rig:
    """The motor and bridge in time: state ``i`` (A), ``w`` (rad/s), ``th`` (rad) and whether the shaft
    is stuck (``stuck``; else it slides in direction ``s``).

    ``events`` counts what happened: breakaways, stops (a sliding shaft stuck), reversals and the
    current reaching zero in fast decay (the diodes blocking).
    """

    MAX_EVENTS_PER_PHASE = 10_000  # a guard against a chattering bug, not physics

    def __init__(self, motor: Motor = DEFAULT_MOTOR):
        m = self.motor = motor
        self.i = self.w = self.th = 0.0
        self.stuck, self.s = True, 0
        self.events = dict(breakaway=0, stop=0, reversal=0, current_zero=0)
        self._F, self._Kt, self._J = m.F, m.Kt, m.J
        # x = (i, w): x' = A x + c, c = (v / L, -tau_f / J)
        self._A = ((-m.R / m.L, -m.Ke / m.L), (m.Kt / m.J, -m.b / m.J))
        (a11, a12), (a21, a22) = self._A
        self._det = a11 * a22 - a12 * a21  # (R b + Ke Kt) / (L J) > 0: A is invertible
        self._half_tr = 0.5 * (a11 + a22)
        self._q2 = self._half_tr**2 - self._det  # eigenvalues half_tr +- sqrt(q2)
        self._cache: dict[tuple[str, float], tuple] = {}

    # ---- closed forms -------------------------------------------------------------------------------

    def _propagator(self, t: float, cache: bool = False) -> tuple:
        """``e^{At}`` as (p11, p12, p21, p22) and the w row of ``A^-1 (e^{At} - I)`` as (q1, q2); cached
        when ``cache`` (a whole PWM phase, whose duration recurs every period)."""
        key = ("slide", t)
        hit = self._cache.get(key) if cache else None
        if hit is not None:
            return hit
        s, q2 = self._half_tr, self._q2
        # e^{At} = C I + S (A - s I) with C = e^{st} cosh(qt), S = e^{st} sinh(qt)/q (Cayley-Hamilton)
        z = q2 * t * t
        if abs(z) < 1e-6:  # near-critical damping or a tiny t: the series, no 0/0
            es = math.exp(s * t)
            C = es * (1.0 + z / 2.0 + z * z / 24.0)
            S = es * t * (1.0 + z / 6.0 + z * z / 120.0)
        elif q2 > 0:
            q = math.sqrt(q2)
            e1, e2 = math.exp((s + q) * t), math.exp((s - q) * t)  # no overflow of cosh(qt) e^{st}
            C, S = 0.5 * (e1 + e2), 0.5 * (e1 - e2) / q
        else:
            w = math.sqrt(-q2)
            es = math.exp(s * t)
            C, S = es * math.cos(w * t), es * math.sin(w * t) / w
        (a11, a12), (a21, a22) = self._A
        p = (C + S * (a11 - s), S * a12, S * a21, C + S * (a22 - s))
        qrow = (
            (-a21 * (p[0] - 1.0) + a11 * p[2]) / self._det,
            (-a21 * p[1] + a11 * (p[3] - 1.0)) / self._det,
        )
        out = (p, qrow)
        if cache:
            self._cache[key] = out
        return out

    def _steady(self, v: float, tau: float) -> tuple[float, float]:
        """Equilibrium (i, w) of a sliding phase under ``v`` (V) with friction torque ``tau`` (N·m)."""
        m = self.motor
        d = m.R * m.b + m.Ke * m.Kt
        return (v * m.b + m.Ke * tau) / d, (m.Kt * v - m.R * tau) / d

    def _derivative_zeros(self, j: int, d: tuple[float, float], h: float) -> list[float]:
        """Times in (0, h) where ``d/dt [e^{At} d]_j`` vanishes: the bracket ends of monotone pieces."""
        (a11, a12), (a21, a22) = self._A
        s, q2 = self._half_tr, self._q2
        e = (a11 * d[0] + a12 * d[1], a21 * d[0] + a22 * d[1])  # the derivative is [e^{At} e]_j
        alpha = e[j]
        beta = (a11 - s) * e[0] + a12 * e[1] if j == 0 else a21 * e[0] + (a22 - s) * e[1]
        if beta == 0.0:
            return []  # alpha cosh(qt) never vanishes (or the component is constant)
        u = -alpha / beta  # zero where tanh(qt)/q = u (tan for complex q, t itself at q = 0)
        if q2 > 0:
            q = math.sqrt(q2)
            t = math.atanh(q * u) / q if 0.0 < u < 1.0 / q else -1.0
            return [t] if 0.0 < t < h else []
        if q2 == 0:
            return [u] if 0.0 < u < h else []
        w = math.sqrt(-q2)
        t = math.atan(w * u) / w
        if t <= 0.0:
            t += math.pi / w
        zeros = []
        while t < h:  # complex eigenvalues: every half period of the oscillation
            zeros.append(t)
            t += math.pi / w
        return zeros

    def _slide_state(self, t, x0, xss, d, cache=False):
        (p11, p12, p21, p22), (q1, q2) = self._propagator(t, cache)
        i = xss[0] + p11 * d[0] + p12 * d[1]
        w = xss[1] + p21 * d[0] + p22 * d[1]
        th = x0[2] + xss[1] * t + q1 * d[0] + q2 * d[1]
        return i, w, th

    def _first_zero(self, j: int, sgn: int, x0, xss, d, h: float, cache: bool) -> float | None:
        """First t in (0, h] where ``sgn * x_j`` reaches 0 from above, or None. At t = 0 it may be 0 (a
        shaft that just broke away or reversed, a current just starting): the caller chose ``sgn`` as
        the direction it moves, so the first monotone piece is rising and is skipped."""
        bounds = [0.0, *self._derivative_zeros(j, d, h), h]

        def g(t, cache=False):
            return sgn * self._slide_state(t, x0, xss, d, cache)[j]

        ga = sgn * x0[j]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            gb = g(b, cache and b == h)
            if ga > 0.0 and gb <= 0.0:
                if gb == 0.0:
                    return b
                return brentq(g, a, b, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=200)
            ga = gb
        return None

    # ---- phases ---------------------------------------------------------------------------------------

    def _at_rest(self, v: float) -> None:
        """At w = 0: stick if the friction can hold the armature torque, else slide its way; at the
        level itself the current's trend under ``v`` decides."""
        F, Kt, R = self._F, self._Kt, self.motor.R
        excess = Kt * abs(self.i) - F
        tol = 1e-12 * max(F, Kt * abs(self.i))
        if excess > tol:
            self.stuck, self.s = False, _sign(self.i)
        elif excess < -tol:
            self.stuck, self.s = True, 0
        else:
            d = _sign(self.i) or _sign(v)
            if d and d * (v - R * self.i) > 0:
                self.stuck, self.s = False, d
            else:
                self.stuck, self.s = True, 0

    def _held(self, v: float, h: float, isign: int, cache: bool) -> float:
        """Conducting with the shaft stuck: ``L i' = v - R i``. Stops at a breakaway or, with ``isign``,
        at the current reaching 0. Returns the time used."""
        m = self.motor
        tau_e = m.tau_e
        i0, iss = self.i, v / m.R
        ib = _sign(iss) * self._F / self._Kt
        t_e, kind = h, None
        if isign and isign * iss < 0 < isign * i0:
            t = tau_e * math.log1p(-i0 / iss)
            if t < t_e:
                t_e, kind = t, "current_zero"
        if abs(iss) > abs(ib) and _sign(iss) * i0 <= abs(ib):
            t = tau_e * math.log((i0 - iss) / (ib - iss))
            if t < t_e:
                t_e, kind = max(t, 0.0), "breakaway"
        if kind is None:
            a = self._cache.get(("held", h)) if cache else None
            if a is None:
                a = math.exp(-h / tau_e)
                if cache:
                    self._cache["held", h] = a
            self.i = iss + (i0 - iss) * a
            return h
        self.events[kind] += 1
        if kind == "current_zero":
            self.i = 0.0
        else:
            self.i = ib  # exactly at the level: the slide starts with zero acceleration
            self.stuck, self.s = False, _sign(iss)
        return t_e

    def _slide(self, v: float, h: float, isign: int, cache: bool) -> float:
        """Conducting and sliding in direction ``s``. Stops at w = 0 (then sticks or reverses) or, with
        ``isign``, at the current reaching 0. Returns the time used."""
        x0 = (self.i, self.w, self.th)
        xss = self._steady(v, self._F * self.s)
        d = (x0[0] - xss[0], x0[1] - xss[1])
        t_w = self._first_zero(1, self.s, x0, xss, d, h, cache)
        t_i = self._first_zero(0, isign, x0, xss, d, h, cache) if isign else None
        if t_w is None and t_i is None:
            self.i, self.w, self.th = self._slide_state(h, x0, xss, d, cache)
            return h
        if t_i is not None and (t_w is None or t_i < t_w):
            self.i, self.w, self.th = self._slide_state(t_i, x0, xss, d)
            self.i = 0.0
            self.events["current_zero"] += 1
            return t_i
        self.i, self.w, self.th = self._slide_state(t_w, x0, xss, d)
        self.w = 0.0
        self._at_rest(v)
        self.events["stop" if self.stuck else "reversal"] += 1
        return t_w

    def _float(self, h: float) -> None:
        """Fast decay with the diodes blocking: i = 0, the shaft coasts against b and F until it sticks."""
        if self.stuck:
            return
        m, F, J, s, w0 = self.motor, self._F, self._J, self.s, self.w
        if F > 0:  # time to stop: J w' = -b w - F s
            t_stop = J * abs(w0) / F if m.b == 0 else (J / m.b) * math.log1p(m.b * abs(w0) / F)
        else:
            t_stop = math.inf
        t = min(h, t_stop)
        x = m.b * t / J
        phi1, phi2 = _phi12(x)
        self.th += w0 * t * phi1 - F * s * t * t / J * phi2
        if t_stop <= h:
            self.w, self.stuck, self.s = 0.0, True, 0
            self.events["stop"] += 1
        else:
            self.w = w0 * math.exp(-x) - F * s * t / J * phi1

    def _run_phase(self, v: float, h: float, isign: int, cache: bool) -> float:
        """Conducting under ``v`` for up to ``h`` (stuck or sliding); returns the time used."""
        if self.stuck:
            return self._held(v, h, isign, cache)
        return self._slide(v, h, isign, cache)

    def phase(self, on: bool, v_on: float, h: float) -> None:
        """Advance one PWM phase of ``h`` seconds: the on-phase at ``v_on`` (V) or the off-phase."""
        m = self.motor
        for n in range(self.MAX_EVENTS_PER_PHASE):
            if h <= 0.0:
                return
            cache = n == 0  # a whole phase: its duration recurs; what is left after an event does not
            if on or m.decay == "slow":
                h -= self._run_phase(v_on if on else 0.0, h, 0, cache)
            elif self.i != 0.0:  # coast: the current freewheels against the supply until it dies
                h -= self._run_phase(-m.Vs * _sign(self.i), h, _sign(self.i), cache)
            elif abs(m.Ke * self.w) > m.Vs:  # back-EMF above the supply: the diodes conduct it back
                isign = -_sign(self.w)
                h -= self._run_phase(-m.Vs * isign, h, isign, cache)
            else:
                self._float(h)
                return
        raise RuntimeError(f"more than {self.MAX_EVENTS_PER_PHASE} events in one PWM phase")

    def hold(self, count: int, t0: float, t1: float, marks=()) -> list[float]:
        """Apply PWM ``count`` (-255..255) from ``t0`` to ``t1`` (s, absolute: the PWM timer runs on
        across holds) and return the shaft angle (rad) at each time of ``marks`` inside ``[t0, t1]``."""
        m = self.motor
        t0, t1 = float(t0), float(t1)  # Python floats: numpy scalars would be slower in the phase loop
        if not -255 <= count <= 255:
            raise ValueError(f"PWM count {count} outside -255..255")
        D, f, Tp = abs(count) / 255.0, m.f_pwm, m.period
        v_on = m.Vs * _sign(count)
        eps = 1e-9 * Tp  # edges closer than this are one edge (rounding of n / f)
        marks = sorted(float(x) for x in marks if t0 <= x <= t1)
        edges = [
            e
            for n in range(math.floor(t0 * f) - 1, math.ceil(t1 * f) + 1)
            for e in (n * Tp, (n + D) * Tp)
            if t0 + eps < e < t1 - eps and all(abs(e - x) > eps for x in marks)
        ]
        pts = [t0]
        for e in sorted(edges + [x for x in marks if t0 + eps < x < t1 - eps]) + [t1]:
            if e - pts[-1] > eps or e == t1:
                pts.append(e)
        angles = {x: self.th for x in marks if x <= t0 + eps}
        todo = [x for x in marks if x > t0 + eps]
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            mid = 0.5 * (a + b) * f
            on = mid - math.floor(mid) < D
            dur = b - a
            for c in (D * Tp, Tp - D * Tp):  # the canonical durations, so that the cache hits
                if abs(dur - c) <= eps:
                    dur = c
            self.phase(on, v_on, dur)
            while todo and todo[0] <= b + eps:
                angles[todo.pop(0)] = self.th
        return [angles[x] for x in marks]


def record(
    counts=DEFAULT_COUNTS,
    *,
    motor: Motor = DEFAULT_MOTOR,
    hold: float = 0.25,
    window: float = 0.05,
    cpr: float | None = POLOLU_CPR,
    speed_noise: float = 0.0,
    seed: int = 0,
) -> PwmRecord:
    """Record an open-loop PWM staircase on the bench, the motor starting at rest.

    Parameters
    ----------
    counts : sequence of int
        PWM counts (-255..255), one per step; the default sweeps -255 to 249 by 8.
    motor : Motor
        The motor and bridge.
    hold : float
        Time each count is held, s; it is the record's sample time T. The default is 7 tau_m, but in
        coast mode the back-EMF damps the shaft only while the bridge conducts, so the approach takes
        about tau_m / D (longer still at the edge of the dead band): there the steps do not settle
        and the staircase lags, as on a real bench.
    window : float
        Encoder speed window at the end of each hold, s (``0 < window <= hold``).
    cpr : float or None
        Encoder counts per output revolution (default: Pololu's 12 CPR magnetic encoder through
        29.86:1); None for an ideal angle sensor (the mean speed over the window, no quantisation).
    speed_noise : float
        Standard deviation of white noise added to every speed sample (y_0 too), rad/s.
    seed : int
        Seed of the noise and of the encoder's initial phase within a count.

    Returns
    -------
    PwmRecord
        ``len(counts) + 1`` rows at ``t_k = k hold``: ``u_k = count_k / 255 * Vs`` (V; the last row
        repeats the last command, nothing after it is recorded) and ``y_k`` the speed measured at
        ``t_k`` (rad/s; ``y_0`` at rest).
    """
    counts = [int(c) for c in counts]
    if not counts:
        raise ValueError("no PWM counts")
    if not 0 < window <= hold:
        raise ValueError(f"need 0 < window <= hold, got window {window} s, hold {hold} s")
    rng = np.random.default_rng(seed)
    phase0 = rng.uniform() if cpr else 0.0  # where in a count the encoder starts
    rig = Rig(motor)
    K = len(counts)
    t = np.arange(K + 1) * hold
    th_end, th_start = np.zeros(K + 1), np.zeros(K + 1)
    for k, c in enumerate(counts):
        ts = t[k + 1] - window
        th_start[k + 1], th_end[k + 1] = rig.hold(c, t[k], t[k + 1], marks=(ts, t[k + 1]))
    if cpr:  # what a counter holds: whole counts
        n_end = np.floor(th_end * cpr / (2 * np.pi) + phase0)
        n_start = np.floor(th_start * cpr / (2 * np.pi) + phase0)
        y = (n_end - n_start) * 2 * np.pi / (cpr * window)
    else:
        y = (th_end - th_start) / window
    if speed_noise:
        y = y + rng.normal(0.0, speed_noise, y.size)
    u = np.array(counts + counts[-1:], float) / 255.0 * motor.Vs
    return PwmRecord(t, u, y)


def coast_speed(motor: Motor, count: int) -> float:
    """The coast-mode average with L -> 0 (rad/s): the current stops each period, so the back-EMF only
    acts while the bridge conducts and ``D (Vs - Ke w) / R = F / Kt`` (b = 0): ``w = (Vs - F_V / D) / Ke``;
    0 inside the dead band ``D <= F_V / Vs``."""
    D = abs(count) / 255.0
    if D * motor.Vs <= motor.friction_v:
        return 0.0
    return _sign(count) * (motor.Vs - motor.friction_v / D) / motor.Ke


def averaged_speed(motor: Motor, count: int) -> float:
    """The averaged continuous model (rad/s): mean voltage ``D Vs`` on the motor, ``w = D Vs / Ke``."""
    return count / 255.0 * motor.Vs / motor.Ke
