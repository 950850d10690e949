"""Independent bench-record generator for the discrepancy tests: a servo loop simulated without
``servosynth.verification.sampled``, recorded the way a bench records it.

Nothing here calls the replay simulator, the plant builders or the controller classes of servosynth:
the plant equations (Kim's flexible joint from its physical parameters, or a user's A, B, C), the
delayed-output controller of Kim's eq (7) and the stick-slip integration are written out again.

Integration: between events the plant is a smooth ODE integrated by scipy's DOP853 at rtol 1e-12
(not matrix exponentials); Coulomb friction is a set-valued force handled by terminal events of
our own: a sliding element stops when its velocity crosses zero, sticks if the friction can hold
it (the holding force from the constrained dynamics is within the friction level) or else
reverses; a stuck element breaks away when its holding force reaches the level. When several
elements sit at zero velocity, every stick/slide assignment is tried and the consistent one with
the most stuck elements taken. Gear backlash in the joint spring is in the right-hand side itself
(the spring torque ``Ks (delta - clip(delta, -b/2, b/2))``); the kinks at ``delta = +-b/2`` are
terminal events, so that DOP853 restarts there instead of stepping across them.

The bench (one sample ``k`` at ``t = kT``, the record's time origin on a sample instant)::

    y_sensor(t) = C x (through a first-order sensor filter if ``sensor_lag``)
    controller input   = ADC(y_sensor(kT) + N(0, sensor_noise))           noise INSIDE the loop
    u_command          = -(sum K_i y(k - i h) + sum K_int xi)            Kim's eq (7)
    wire               = DAC(u_command), switched at kT + delay          <- the recorder logs u here
    amplifier          = offset, play, dead band (a_pos, a_neg), saturation  (after the log point)
    plant              + load torque, Coulomb friction (stick-slip)

The recorder samples ``y_sensor`` and the wire at jittered instants about ``record_dt`` apart, adds
its own white noise to y and rounds y to ``rec_quantum`` (u to ``u_quantum``). The loop starts
in the linear equilibrium at ``r(0)`` (the integrator holds the load torque), as a bench that has
been regulating before the recorder starts.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

KIM_PHYSICAL = dict(
    Kp=4.8,
    R=8.19,
    Kb=0.0388,
    Kt=0.0388,
    Ka=6.0,
    n=436.7,
    Ks=200.0,
    Fm=0.004264,
    Jm=0.000003,
    F=0.207,
    J=0.3,
    Bm=0.0,
    BL=0.0,
    backlash=0.0,
)  # (Kim, section II; backlash, rad of thm/n - th, is not in the paper)


@dataclass(frozen=True)
class Friction:
    level: float  # N·m
    vel: int  # index of the velocity it opposes
    column: np.ndarray  # dx/dt per N·m


@dataclass(frozen=True)
class Backlash:
    half: float  # half the play, rad
    deflection: np.ndarray  # delta = deflection @ x, rad
    column: np.ndarray  # dx/dt per rad of spring deflection (stiffness times the torque column)


@dataclass(frozen=True)
class Plant:
    A: np.ndarray  # with the spring in contact
    B: np.ndarray
    C: np.ndarray
    E: np.ndarray  # load-torque column
    friction: tuple[Friction, ...] = ()
    backlash: tuple[Backlash, ...] = ()


def kim_plant(**changes) -> Plant:
    """Kim's drive written from the physical equations of section II.

    Motor: ``Jm wm' = Kt (Ka u - Kb wm)/R - (Ks/n)(thm/n - th) - Bm wm + f_m``;
    load: ``J w' = Ks (thm/n - th) - BL w + f_L + T_d``; x = (Kp th, w, thm/n, wm/n).
    """
    p = {**KIM_PHYSICAL, **changes}
    Kp, n, Jm, J, Ks = p["Kp"], p["n"], p["Jm"], p["J"], p["Ks"]
    A = np.zeros((4, 4))
    A[0, 1] = Kp
    A[1, 0], A[1, 1], A[1, 2] = -Ks / (J * Kp), -p["BL"] / J, Ks / J
    A[2, 3] = 1.0
    A[3, 0] = Ks / (n * n * Jm * Kp)
    A[3, 2] = -Ks / (n * n * Jm)
    A[3, 3] = -(p["Kt"] * p["Kb"] / (p["R"] * Jm) + p["Bm"] / Jm)
    B = np.array([0.0, 0.0, 0.0, p["Ka"] * p["Kt"] / (p["R"] * Jm * n)])
    load = np.array([0.0, 1.0 / J, 0.0, 0.0])
    motor = np.array([0.0, 0.0, 0.0, 1.0 / (n * Jm)])
    fr = tuple(f for f in (Friction(p["Fm"], 3, motor), Friction(p["F"], 1, load)) if f.level > 0)
    spring = Ks * np.array(
        [0.0, 1.0 / J, 0.0, -1.0 / (n * n * Jm)]
    )  # torque on the load, reaction on the motor
    gb = (
        (Backlash(0.5 * p["backlash"], np.array([-1.0 / Kp, 0.0, 1.0, 0.0]), spring),)
        if p["backlash"]
        else ()
    )
    return Plant(A, B, np.array([1.0, 0.0, 0.0, 0.0]), load, fr, gb)


def linear_plant(section: dict) -> Plant:
    """A user's ``plant: {model: linear, ...}`` section."""
    A = np.asarray(section["A"], float)
    fr = tuple(
        Friction(float(f["level"]), int(f["velocity_index"]), np.asarray(f["column"], float))
        for f in section.get("friction", [])
        if f["level"] > 0
    )
    E = section.get("E_disturbance")
    return Plant(
        A,
        np.asarray(section["B"], float).ravel(),
        np.asarray(section["C"], float).ravel(),
        np.zeros(A.shape[0]) if E is None else np.asarray(E, float),
        fr,
    )


@dataclass(frozen=True)
class Controller:
    """Delayed-output feedback with error integrators (Kim's eq (7), any h, delays, integrators).

    ``u = -(sum_i K_i y(k - i h) + sum_j K_{nd+1+j} xi_j)``; ``xi_j+ = xi_j + T xi_{j+1}``,
    ``xi_m+ = xi_m + T (y - r)`` (xi_1 is the outermost, Kim's x5).
    """

    T: float
    h: int
    n_delays: int
    n_int: int
    gains: tuple[float, ...]

    @classmethod
    def from_spec(cls, spec: dict, gains: dict) -> Controller:
        m = spec["method"]
        nd, ni = int(m["n_delays"]), int(m["integrators"])
        names = [f"K{i + 1}" for i in range(nd + 1 + ni)]
        return cls(float(spec["sample_time"]), int(m["h"]), nd, ni, tuple(float(gains[k]) for k in names))


@dataclass(frozen=True)
class OpenLoop:
    """A signal generator in place of the controller: the command is the reference, ``u(k) = r(kT)``."""

    T: float
    h: int = 1
    n_delays: int = 0
    n_int: int = 0
    gains: tuple[float, ...] = ()


@dataclass(frozen=True)
class Bench:
    """The loop around the plant: what a real bench has. Units: s, output units, input units, N·m."""

    delay: float = 0.0
    sensor_lag: float | None = None
    sensor_noise: float = 0.0
    adc_step: float | None = None
    dac_step: float | None = None
    offset: float = 0.0
    play: float = 0.0
    dead_band: tuple[float, float] = (0.0, 0.0)  # (positive, negative) thresholds
    saturation: float | None = None
    load_torque: float = 0.0
    seed: int = 0

    def amplifier(self, u: float, play_state: float) -> tuple[float, float]:
        u = u + self.offset
        if self.play:
            h = 0.5 * self.play
            play_state = min(max(play_state, u - h), u + h)
            u = play_state
        ap, an = self.dead_band
        u = u - ap if u > ap else (u + an if u < -an else 0.0)
        if self.saturation is not None:
            u = min(max(u, -self.saturation), self.saturation)
        return u, play_state


@dataclass
class _Sys:
    """Plant (+ sensor-filter state) with friction modes."""

    plant: Plant
    lag: float | None
    d: float
    F: np.ndarray = field(init=False)
    G: np.ndarray = field(init=False)

    def __post_init__(self):
        p = self.plant
        n = p.A.shape[0]
        self.n = n
        self.N = n + (1 if self.lag else 0)
        F = np.zeros((self.N, self.N))
        F[:n, :n] = p.A
        if self.lag:
            F[n, :n] = p.C / self.lag
            F[n, n] = -1.0 / self.lag
        self.F = F
        pad = lambda v: np.concatenate([v, np.zeros(self.N - n)])  # noqa: E731
        self.Bp, self.Ep = pad(p.B), pad(p.E)
        self.cols = [pad(f.column) for f in p.friction]
        self.vel = [f.vel for f in p.friction]
        self.lev = [f.level for f in p.friction]
        self.gb = [(g.half, pad(g.deflection), pad(g.column)) for g in p.backlash]

    def deflections(self, x):
        return [float(d @ x) for _, d, _ in self.gb]

    def contacts(self, x):
        """+-1 in contact on that side, 0 apart (on the boundary: apart)."""
        d = self.deflections(x)
        return tuple(int(np.sign(v)) if abs(v) > g[0] else 0 for v, g in zip(d, self.gb, strict=True))

    def output(self, x):
        return x[self.n] if self.lag else float(self.plant.C @ x[: self.n])

    def _drive(self, x, u, mode):
        # everything except the holding forces of the stuck elements
        f = self.F @ x + self.Bp * u + self.Ep * self.d
        for h, d, c in self.gb:  # F has the spring in contact; the play removes clip(delta) of it
            f = f - c * min(max(float(d @ x), -h), h)
        for i, s in enumerate(mode):
            if s:
                f = f - s * self.lev[i] * self.cols[i]
        return f

    def holding(self, x, u, mode):
        """Forces of the stuck elements that keep their velocities at zero (N·m)."""
        st = [i for i, s in enumerate(mode) if s == 0]
        if not st:
            return {}
        f = self._drive(x, u, mode)
        G = np.array([[self.cols[j][self.vel[i]] for j in st] for i in st])
        lam = np.linalg.solve(G, -np.array([f[self.vel[i]] for i in st]))
        return dict(zip(st, lam, strict=True))

    def rhs(self, x, u, mode):
        f = self._drive(x, u, mode)
        for i, lam in self.holding(x, u, mode).items():
            f = f + lam * self.cols[i]
        for i, s in enumerate(mode):
            if s == 0:
                f[self.vel[i]] = 0.0
        return f

    def resolve(self, x, u, mode, forced=None):
        """Consistent mode at a state where some velocities are zero (fewest sliding first);
        ``forced`` maps an element breaking away to its new direction."""
        forced = forced or {}
        zero = [i for i in range(len(mode)) if mode[i] == 0 or abs(x[self.vel[i]]) < 1e-13]
        best = None
        options = [(forced[i],) if i in forced else (0, 1, -1) for i in zero]
        for assign in itertools.product(*options):
            m = list(mode)
            for i, s in zip(zero, assign, strict=True):
                m[i] = s
            m = tuple(m)
            lam = self.holding(x, u, m)
            if any(abs(v) > self.lev[i] * (1 + 1e-9) for i, v in lam.items()):
                continue
            acc = self.rhs(x, u, m)
            if any(m[i] != 0 and i not in forced and acc[self.vel[i]] * m[i] <= 0 for i in zero):
                continue
            key = (sum(1 for s in assign if s != 0), assign)
            if best is None or key < best[0]:
                best = (key, m)
        if best is None:
            raise RuntimeError(f"bench rig: no consistent friction mode at x = {x}")
        return best[1]

    def events(self, u, mode, contact=()):
        """Terminal event functions and, per event, (element, new direction or None for a stop);
        a contact switch is ("contact", j, new state)."""
        evs, meta = [], []
        for j, c in enumerate(contact):
            h, d = self.gb[j][0], self.gb[j][1]
            for sg in (c,) if c else (1, -1):  # positive inside: c delta - h in contact, h - sg delta apart
                if c:
                    evs.append(lambda t, x, d=d, h=h, c=c: c * float(d @ x) - h)
                else:
                    evs.append(lambda t, x, d=d, h=h, sg=sg: h - sg * float(d @ x))
                meta.append(("contact", j, 0 if c else sg))
        for i, s in enumerate(mode):
            if s:
                evs.append(lambda t, x, i=i, s=s: s * x[self.vel[i]])
                meta.append((i, None))
            else:
                for sg in (1.0, -1.0):  # holding force reaches +level: the drive pushes the other way
                    evs.append(lambda t, x, i=i, sg=sg: self.lev[i] - sg * self.holding(x, u, mode)[i])
                    meta.append((i, -int(sg)))
        for ev in evs:
            ev.terminal, ev.direction = True, -1
        return evs, meta


def _integrate(sys: _Sys, x, mode, ta, tb, u, t_out, out):
    """Advance from ta to tb with constant u; fill ``out[j]`` for the output times in (ta, tb]."""
    guard = 0
    if 0 in mode:  # the command just changed: a stuck element may have to break away
        mode = sys.resolve(x, u, mode)
    contact = sys.contacts(x)
    while tb - ta > 1e-13:
        evs, meta = sys.events(u, mode, contact)
        sol = solve_ivp(
            lambda t, z, mode=mode: sys.rhs(z, u, mode),
            (ta, tb),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-14,
            events=evs or None,
            dense_output=True,
        )
        t_end = sol.t[-1]
        sel = np.flatnonzero((t_out > ta) & (t_out <= t_end))
        for j in sel:
            out[j] = sys.output(sol.sol(t_out[j]))
        x = sol.y[:, -1].copy()
        if sol.status == 1:
            fired = [meta[j] for j, te in enumerate(sol.t_events) if len(te)]
            for m in [m for m in fired if m[0] == "contact"]:
                contact = contact[: m[1]] + (m[2],) + contact[m[1] + 1 :]
            fired = [m for m in fired if m[0] != "contact"]
            if not fired:  # a contact switch only: the spring torque is continuous, the mode stays
                guard = guard + 1 if t_end - ta < 1e-12 else 0
                if guard > 20:
                    raise RuntimeError(f"bench rig: Zeno-like contact switching at t = {t_end}")
                ta = t_end
                continue
            forced = {i: s for i, s in fired if s is not None}
            stopped = {i for i, s in fired if s is None}
            for i in stopped:
                x[sys.vel[i]] = 0.0
            new = sys.resolve(x, u, tuple(0 if i in stopped else s for i, s in enumerate(mode)), forced)
            guard = guard + 1 if t_end - ta < 1e-12 else 0
            if guard > 20:
                raise RuntimeError(f"bench rig: Zeno-like mode switching at t = {t_end}")
            mode = new
            for i, s in enumerate(mode):
                if s == 0:
                    x[sys.vel[i]] = 0.0
        ta = t_end
    return x, mode


def equilibrium(plant: Plant, ctl: Controller, y0: float, d: float):
    """Plant state, held command and controller integrators of the linear equilibrium at y = r = y0."""
    n = plant.A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n], M[n, :n] = plant.A, plant.B, plant.C
    sol = np.linalg.solve(M, np.concatenate([-plant.E * d, [y0]]))
    x, u0 = sol[:n], float(sol[n])
    for g in plant.backlash:  # the same spring torque with the teeth in contact: shift by b/2
        tau = float(g.deflection @ x)
        if abs(tau) > 1e-15:
            # move along the motion that changes the deflection but no force and not y
            A_gap = plant.A - np.outer(g.column, g.deflection)
            v = np.linalg.svd(np.vstack([A_gap, plant.C]))[2][-1]
            x = x + np.sign(tau) * g.half * v / float(g.deflection @ v)
    xi = np.zeros(ctl.n_int)
    if ctl.n_int:
        ky = sum(ctl.gains[: ctl.n_delays + 1]) * y0
        xi[0] = -(u0 + ky) / ctl.gains[ctl.n_delays + 1]
    return x, u0, xi


@dataclass(frozen=True)
class Record:
    """What the recorder wrote (``t, y, r, u``) and the truth at the sample instants."""

    t: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u: np.ndarray
    sample_t: np.ndarray
    y_true: np.ndarray  # sensor output at kT, before noise
    u_command: np.ndarray
    u_applied: np.ndarray


def run(
    plant: Plant,
    ctl: Controller,
    bench: Bench,
    reference,
    t_final: float,
    *,
    record_dt: float | None = None,
    jitter: float = 0.25,
    rec_noise: float = 0.0,
    rec_quantum: float = 0.0,
    u_quantum: float = 0.0,
    rec_seed: int = 1,
) -> Record:
    """Run the bench over ``[0, t_final]`` and record it.

    ``reference(t)`` is vectorised. ``record_dt`` None records once per sample at kT (the
    controller's own log: its measured y and its command).
    """
    T = ctl.T
    K = int(np.floor(t_final / T + 1e-9))
    sys = _Sys(plant, bench.sensor_lag, bench.load_torque)
    r0 = float(reference(0.0))
    x_p, u0, xi = equilibrium(plant, ctl, r0, bench.load_torque)
    x = np.concatenate([x_p, [r0]]) if bench.sensor_lag else x_p
    mode = sys.resolve(x, u0, tuple(0 for _ in plant.friction))
    rng = np.random.default_rng(bench.seed)
    L = ctl.n_delays * ctl.h
    past = [r0] * L  # y(k-1) .. y(k-L)
    rng_rec = np.random.default_rng(rec_seed)
    if record_dt is None:
        t_rec = np.arange(K + 1) * T
    else:
        t_rec = np.arange(0.0, K * T - record_dt, record_dt)
        t_rec[1:] += rng_rec.uniform(-jitter, jitter, t_rec.size - 1) * record_dt
    y_rec = np.full(t_rec.size, np.nan)
    wire_prev = u0 if not bench.dac_step else round(u0 / bench.dac_step) * bench.dac_step
    applied_prev, play_state = bench.amplifier(wire_prev, wire_prev + bench.offset)
    play_state = wire_prev + bench.offset
    cuts = []  # (time the wire changes, wire value)
    ys, ucmd, uapp, ymeas = np.empty(K + 1), np.empty(K + 1), np.empty(K + 1), np.empty(K + 1)
    noise = bench.sensor_noise * rng.standard_normal(K + 1)
    rk = np.asarray(reference(np.arange(K + 1) * T), float) * np.ones(K + 1)
    for k in range(K + 1):
        tk = k * T
        ys[k] = sys.output(x)
        ym = ys[k] + noise[k]
        if bench.adc_step:
            ym = round(ym / bench.adc_step) * bench.adc_step
        ymeas[k] = ym
        g = ctl.gains
        yd = [ym] + past
        if isinstance(ctl, OpenLoop):
            u = float(rk[k])
        else:
            u = -sum(g[i] * yd[i * ctl.h] for i in range(ctl.n_delays + 1))
            u -= sum(g[ctl.n_delays + 1 + j] * xi[j] for j in range(ctl.n_int))
        ucmd[k] = u
        xi_new = xi.copy()
        for j in range(ctl.n_int - 1):
            xi_new[j] = xi[j] + T * xi[j + 1]
        if ctl.n_int:
            xi_new[-1] = xi[-1] + T * (ym - rk[k])
        xi = xi_new
        past = ([ym] + past)[:L]
        wire = round(u / bench.dac_step) * bench.dac_step if bench.dac_step else u
        applied, play_state = bench.amplifier(wire, play_state)
        uapp[k] = applied
        cuts.append((tk + bench.delay, wire))
        if k == K:
            break
        if bench.delay > 0:
            x, mode = _integrate(sys, x, mode, tk, tk + bench.delay, applied_prev, t_rec, y_rec)
            x, mode = _integrate(sys, x, mode, tk + bench.delay, tk + T, applied, t_rec, y_rec)
        else:
            x, mode = _integrate(sys, x, mode, tk, tk + T, applied, t_rec, y_rec)
        applied_prev = applied
    if record_dt is None:
        y_out, u_out = ymeas, ucmd
    else:
        y_rec[t_rec <= 0.0] = ys[0]
        y_out = y_rec + rec_noise * rng_rec.standard_normal(t_rec.size)
        ct = np.array([c[0] for c in cuts])
        cv = np.array([c[1] for c in cuts])
        idx = np.searchsorted(ct, t_rec, side="right") - 1
        u_out = np.where(idx >= 0, cv[np.maximum(idx, 0)], wire_prev)
    if rec_quantum:
        y_out = np.round(y_out / rec_quantum) * rec_quantum
    if u_quantum:
        u_out = np.round(u_out / u_quantum) * u_quantum
    r_out = np.asarray(reference(t_rec), float) * np.ones(t_rec.size)
    return Record(t_rec, y_out, r_out, u_out, np.arange(K + 1) * T, ys, ucmd, uapp)


def steps(*edges, t_final: float):
    """Piecewise-constant reference: ``steps((t1, v1), (t2, v2), ...)`` starting at 0."""
    ts = np.array([e[0] for e in edges])
    vs = np.array([e[1] for e in edges])

    def r(t):
        t = np.asarray(t, float)
        i = np.searchsorted(ts, t, side="right") - 1
        return np.where(i >= 0, vs[np.maximum(i, 0)], 0.0)

    return r


# ---------------------------------------------------------------------------------------------
# the hidden-effect cases the diagnosis is judged on, each a bench with one or two effects the spec lacks

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
KIM_SPEC = ROOT / "examples" / "kim_flexible_joint.yaml"
KIM_GAINS = ROOT / "examples" / "discrepancy" / "gains.json"
DC_SPEC = ROOT / "examples" / "dc_motor_servo.yaml"
DC_GAINS = ROOT / "examples" / "discrepancy" / "dc_motor_gains.json"
TWO_SPEC = ROOT / "examples" / "two_mass_drive.yaml"
TWO_GAINS = ROOT / "examples" / "discrepancy" / "two_mass_gains.json"

# Kim: potentiometer volts. 0.5 mV sensor noise and a 1 mV ADC step inside the loop; the recorder
# adds 0.5 mV of its own and rounds to 12 bits over 1 V, u to 16 bits over +-10 V, rows every ~5 ms.
KIM_BENCH = dict(sensor_noise=5e-4, adc_step=1e-3, seed=11)
KIM_RECORD = dict(record_dt=0.005, rec_noise=5e-4, rec_quantum=1 / 4096, u_quantum=20 / 65536)
# DC motor: shaft radians from a 4096-line encoder read by the controller; the recorder logs a
# finer analog copy with 0.1 mrad noise, rows every ~0.5 ms, u to 16 bits over +-2.5 V.
DC_BENCH = dict(sensor_noise=2e-4, adc_step=2 * np.pi / 16384, seed=12)
DC_RECORD = dict(record_dt=0.0005, rec_noise=1e-4, rec_quantum=2 * np.pi / 65536, u_quantum=5 / 65536)

# Two-mass drive, measured at the load by a 20-bit absolute encoder (its gains are large: a coarser
# encoder would put volts of quantisation into u); the recorder logs a finer copy, rows every ~0.5 ms.
TWO_BENCH = dict(sensor_noise=2e-6, adc_step=2 * np.pi / 2**20, seed=13)
TWO_RECORD = dict(record_dt=0.0005, rec_noise=2e-6, rec_quantum=2 * np.pi / 2**22, u_quantum=20 / 2**24)

# name: (plant, plant changes, bench changes, truth as {effect: value}); a linear plant's changes
# are "friction.<element>" levels
CASES = {
    "kim/none": ("kim", {}, {}, {}),
    "kim/load_torque": ("kim", {}, {"load_torque": 0.25}, {"constant_disturbance": 0.25}),
    "kim/load_inertia": ("kim", {"J": 0.18}, {}, {"inertia_scale": 0.6}),
    "kim/delay": ("kim", {}, {"delay": 0.02}, {"delay": 0.02}),
    "kim/saturation": ("kim", {}, {"saturation": 0.4}, {"saturation": 0.4}),
    "kim/dead_band": ("kim", {}, {"dead_band": (0.06, 0.06)}, {"dead_zone": 0.06}),
    "kim/sensor_filter": ("kim", {}, {"sensor_lag": 0.03}, {"sensor_lag": 0.03}),
    "kim/delay+load_torque": (
        "kim",
        {},
        {"delay": 0.015, "load_torque": 0.2},
        {"delay": 0.015, "constant_disturbance": 0.2},
    ),
    "kim/gear_backlash": ("kim", {"backlash": 5e-4}, {}, {"gear_backlash": 5e-4}),
    "dc/none": ("dc", {}, {}, {}),
    "dc/dead_zone": ("dc", {}, {"dead_band": (0.8, 0.8)}, {"dead_zone": 0.8}),
    "two/none": ("two", {}, {}, {}),
    "two/motor_friction": ("two", {"friction.motor": 0.05}, {}, {"coulomb_friction": 0.05}),
    "two/load_torque": ("two", {}, {"load_torque": 0.03}, {"constant_disturbance": 0.03}),
    "dc/dead_zone+delay": (
        "dc",
        {},
        {"dead_band": (0.8, 0.8), "delay": 0.002},
        {"dead_zone": 0.8, "delay": 0.002},
    ),
}


def make_case(name: str, t_final: float | None = None, seed_offset: int = 0):
    """``(spec_path, gains_path, Record, truth)`` of one case of :data:`CASES`."""
    import json

    import yaml

    which, pchange, bchange, truth = CASES[name]
    spec_path, gains_path = {
        "kim": (KIM_SPEC, KIM_GAINS),
        "dc": (DC_SPEC, DC_GAINS),
        "two": (TWO_SPEC, TWO_GAINS),
    }[which]
    spec = yaml.safe_load(spec_path.read_text())
    ctl = Controller.from_spec(spec, json.loads(gains_path.read_text())["gains"])
    if which == "kim":
        tf = t_final or 20.0
        plant = kim_plant(**pchange)
        ref = steps((0.525, 0.2), (0.5 * tf + 0.025, 0.05), t_final=tf)
        bench, rec = {**KIM_BENCH}, KIM_RECORD
    else:
        tf = t_final or (3.0 if which == "dc" else 2.0)
        section = {**spec["plant"], "friction": [dict(f) for f in spec["plant"].get("friction", [])]}
        for f in section["friction"]:
            f["level"] = pchange.get(f"friction.{f['name']}", f["level"])
        plant = linear_plant(section)
        ref = steps((0.1025, 0.5), (0.5 * tf + 0.0025, 0.2), t_final=tf)
        bench, rec = ({**DC_BENCH}, DC_RECORD) if which == "dc" else ({**TWO_BENCH}, TWO_RECORD)
    bench["seed"] += seed_offset
    record = run(plant, ctl, Bench(**bench, **bchange), ref, tf, rec_seed=7 + seed_offset, **rec)
    return spec_path, gains_path, record, truth


def write_csv(record: Record, path, columns=("t", "y", "r", "u")) -> None:
    cols = {"t": record.t, "y": record.y, "r": record.r, "u": record.u}
    rows = np.column_stack([cols[c] for c in columns])
    lines = [",".join(columns)] + [",".join(f"{v:.7g}" for v in row) for row in rows]
    __import__("pathlib").Path(path).write_text("\n".join(lines) + "\n")
