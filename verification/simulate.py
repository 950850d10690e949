"""Sampled-data simulation of a LinearPlant with sticking Coulomb friction under a digital controller.

The plant ``dx/dt = A x + B u + sum_i E_i f_i + E_d d`` runs in continuous time; the controller runs
at ``t = kT`` on the sampled (optionally lagged, quantised) output and its command is held (ZOH),
applied after an optional computational delay. Each :class:`servosynth.plants.FrictionElement` gives a
Coulomb torque ``f_i = -level_i sign(v_i)`` while its velocity ``v_i`` is nonzero. At ``v_i = 0``
the element sticks when the torque needed to hold it, ``|lambda_i| <= level_i``; then ``v_i`` is
held at exactly 0 (the dynamics are projected onto the constraint) until ``|lambda_i|`` reaches
``level_i`` (breakaway). Static and kinetic levels are equal (no Stribeck effect).

Gear backlash (:class:`servosynth.plants.linear.GearBacklash`, a dead band of width ``b`` in a shaft
spring) adds a contact mode per element: in contact on either side (the spring torque
``k (delta -+ b/2)``) or apart (no spring torque). Each is affine too, and the switches
(``delta`` reaching ``+-b/2``) are events of the same kind as a friction element's velocity
reaching zero. The spring torque is continuous across a switch, so a switch changes no state.

Within a sample interval each friction mode (stuck / sliding + / sliding - per element) has affine
dynamics, so two integration strategies are offered:

* :class:`Exact` (default): the augmented state ``[x, u, d, d', 1]`` evolves by ``exp(M_mode t)``,
  exact for constant or piecewise-affine disturbances. Exponentials are cached per (mode,
  substep length); events (velocity zero crossing, breakaway) are found by root-finding on the
  Taylor series of the same exact solution, summed to machine precision over one substep.
* :class:`Stiff`: scipy ``solve_ivp`` (Radau by default) with terminal events, for any
  disturbance ``d(t)``; also the tight-tolerance reference in the tests.
"""

from __future__ import annotations

import itertools
import math
import time
import weakref
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from servosynth.plants.linear import LinearPlant, as_plant


@dataclass(frozen=True)
class Exact:
    """Piecewise matrix-exponential integration (exact for piecewise-affine inputs).

    Parameters
    ----------
    max_substep : float, optional
        Longest event-detection substep, s. Default ``0.5 / rho`` with ``rho`` the spectral radius
        of the plant matrix (and ``1/sensor_lag``), and at most a quarter sample. Sign changes and
        tangential dips of the event functions are detected on this grid, then located exactly.
    """

    max_substep: float | None = None

    @property
    def name(self) -> str:
        return "exact"


@dataclass(frozen=True)
class Stiff:
    """scipy ``solve_ivp`` with terminal events between samples (any disturbance function)."""

    rtol: float = 1e-8
    atol: float = 1e-10
    method: str = "Radau"

    @property
    def name(self) -> str:
        return f"stiff ({self.method}, rtol={self.rtol:g}, atol={self.atol:g})"


@dataclass(frozen=True)
class LoopOptions:
    """The signal chain around the digital controller: what a bench has between the sampler and the plant.

    Each sample ``k`` the chain runs in this order::

        y(kT) -> sensor_lag -> + sensor_noise -> ADC step -> controller -> u_command (what a bench logs)
              -> DAC step -> play (backlash) -> amplifier dead band -> saturation
              -> held (ZOH) from kT + computational_delay -> PWM bridge (pwm_coast)

    Parameters
    ----------
    computational_delay : float
        Delay from the sample to the new command, s, in ``[0, T)``.
    sensor_lag : float, optional
        Time constant of a first-order lag between ``y`` and the sampler, s.
    sensor_noise : float
        Standard deviation of white Gaussian noise on the sampled output, output units. It goes through
        the controller, as on a bench; seeded by ``noise_seed``.
    noise_seed : int
        Seed of the noise stream (the same seed gives the same run).
    adc_step : float, optional
        ADC step of the measured output, output units.
    dac_step : float, optional
        DAC step of the command, input units.
    backlash : float
        Width of a play between the command and the amplifier, input units (the output moves only when the
        input leaves the band ``out +- backlash/2``).
    dead_zone : float
        Half-width of the amplifier dead band, input units: ``|u| <= dead_zone`` gives 0, beyond it
        ``u - dead_zone sign(u)``.
    saturation : float, optional
        Amplifier limit ``|u| <= saturation``, input units.
    disturbance : float, Step, Ramp or callable
        Torque ``d(t)``, N·m, through the plant's ``E_disturbance``. A general callable needs the
        :class:`Stiff` solver (chosen automatically).
    friction : bool
        False simulates the plant without its friction elements.
    pwm_coast : float
        Fraction, in ``[0, 1]``, of each PWM off-time in which an H-bridge in coast (fast-decay) mode
        carries no current: the terminals then float at the back-EMF, so the mean armature voltage
        is ``D Vs + pwm_coast (1 - D) Ke v`` for duty ``D = min(|u| / pwm_supply, 1)`` instead of
        the command ``u = D Vs``. ``Ke v`` is the back-EMF of the state the input drives (``Ke =
        -A[j, j] / B[j]``: all damping of that state taken as electrical). 0: continuous current.
    pwm_supply : float, optional
        The bridge's supply ``Vs``, input units (needed when ``pwm_coast`` > 0). A command above it is
        full duty, ``D = 1``; the command itself is limited by ``saturation``, not here.
    """

    computational_delay: float = 0.0
    sensor_lag: float | None = None
    sensor_noise: float = 0.0
    noise_seed: int = 0
    adc_step: float | None = None
    dac_step: float | None = None
    backlash: float = 0.0
    dead_zone: float = 0.0
    saturation: float | None = None
    disturbance: object = 0.0
    friction: bool = True
    pwm_coast: float = 0.0
    pwm_supply: float | None = None

    def __post_init__(self):
        for name in ("computational_delay", "sensor_noise", "backlash", "dead_zone", "pwm_coast"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"LoopOptions.{name} must be finite and >= 0, got {v}")
        for name in ("sensor_lag", "adc_step", "dac_step", "saturation", "pwm_supply"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"LoopOptions.{name} must be None or finite and > 0, got {v}")
        if self.pwm_coast > 1:
            raise ValueError(f"LoopOptions.pwm_coast must be at most 1, got {self.pwm_coast}")
        if self.pwm_coast and self.pwm_supply is None:
            raise ValueError("LoopOptions.pwm_coast needs pwm_supply (the bridge's supply voltage)")

    def replace(self, **changes) -> LoopOptions:
        from dataclasses import replace

        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, values) -> LoopOptions:
        """Options from a mapping with these field names (other keys ignored; None means absent)."""
        kw = {}
        for f in fields(cls):
            v = values.get(f.name)
            if v is not None:
                kw[f.name] = v
        return cls(**kw)

    def as_mapping(self) -> dict:
        """The options that differ from the defaults (what a spec's ``verification`` section states)."""
        base = LoopOptions()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }

    @property
    def has_command_chain(self) -> bool:
        return bool(self.dac_step or self.backlash or self.dead_zone or self.saturation is not None)

    def command(self, u: float, play: float) -> tuple[float, float]:
        """Applied command and the new play state (the play output) for one controller command ``u``."""
        if self.dac_step:
            u = round(u / self.dac_step) * self.dac_step
        if self.backlash:
            h = 0.5 * self.backlash
            play = min(max(play, u - h), u + h)
            u = play
        if self.dead_zone:
            u = 0.0 if abs(u) <= self.dead_zone else u - math.copysign(self.dead_zone, u)
        if self.saturation is not None:
            u = min(max(u, -self.saturation), self.saturation)
        return u, play

    def command_batch(self, u: np.ndarray, play: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`command` for many runs at once (arrays of shape (R,))."""
        if self.dac_step:
            u = np.round(u / self.dac_step) * self.dac_step
        if self.backlash:
            h = 0.5 * self.backlash
            play = np.minimum(np.maximum(play, u - h), u + h)
            u = play
        if self.dead_zone:
            u = np.where(np.abs(u) <= self.dead_zone, 0.0, u - np.copysign(self.dead_zone, u))
        if self.saturation is not None:
            u = np.minimum(np.maximum(u, -self.saturation), self.saturation)
        return u, play

    def measure(self, y, noise):
        """Sampled measurement the controller sees: ``y`` plus ``noise`` (already scaled), ADC-rounded."""
        y = y + noise
        if self.adc_step:
            y = np.round(y / self.adc_step) * self.adc_step
        return y

    def noise(self, n_samples: int, runs: int | None = None) -> np.ndarray:
        """The noise sequence of a run (``runs``: one independent stream per run, seeds seed, seed+1, ...)."""
        if not self.sensor_noise:
            return np.zeros(n_samples if runs is None else (n_samples, runs))
        if runs is None:
            return self.sensor_noise * np.random.default_rng(self.noise_seed).standard_normal(n_samples)
        return self.sensor_noise * np.stack(
            [np.random.default_rng(self.noise_seed + r).standard_normal(n_samples) for r in range(runs)],
            axis=1,
        )


@dataclass(frozen=True)
class FrictionEvent:
    """A friction mode change: ``kind`` is ``"stick"``, ``"breakaway"`` or ``"reversal"``."""

    t: float
    element: str
    kind: str


@dataclass(frozen=True)
class SimulationStats:
    """How the run was computed (solver honesty) and how long it took.

    ``n_friction_events``: mode changes (stick, breakaway, reversal; simultaneous changes count
    once). ``n_stick_intervals``: times an element entered the stuck state, including at t = 0.
    ``n_contact_events``: gear-backlash switches (teeth leaving or making contact).
    ``n_matrix_exponentials``: exponentials computed in this call (cached per mode and interval
    length, and kept across calls on the same unchanged plant object, so a repeat run counts 0).
    """

    solver: str
    n_samples: int
    n_friction_events: int
    n_stick_intervals: int
    n_matrix_exponentials: int
    substeps_per_interval: int
    wall_time_s: float
    n_contact_events: int = 0


@dataclass(frozen=True)
class Solution:
    """Result of :func:`simulate`.

    ``t`` is the sample grid ``kT`` (or the ``output_dt`` grid); ``x`` (len(t), n) plant states,
    ``y = C x`` true output, ``u`` applied (saturated, quantised, delayed) command held at ``t``,
    ``r`` the reference at ``t``. ``u_command`` and ``y_measured`` are the controller's raw output
    and its input at ``sample_times``. ``stuck[:, i]`` tells whether friction element ``i`` is stuck.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    sample_times: np.ndarray
    stats: SimulationStats
    u_command: np.ndarray
    y_measured: np.ndarray
    stuck: np.ndarray
    events: tuple[FrictionEvent, ...] = ()
    friction_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ()
    T: float = 0.0
    computational_delay: float = 0.0

    def plot(self):
        import matplotlib.pyplot as plt

        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
        ax1.plot(self.t, self.r, "k--", lw=1, label="r")
        ax1.plot(self.t, self.y, lw=1.2, label="y")
        for i, name in enumerate(self.friction_names):
            s = self.stuck[:, i]
            if s.any():
                ax1.fill_between(
                    self.t,
                    0,
                    1,
                    where=s,
                    transform=ax1.get_xaxis_transform(),
                    alpha=0.12,
                    step="post",
                    label=f"{name} stuck",
                )
        ax1.set_ylabel("output")
        ax1.legend(loc="best", fontsize=8)
        ax2.step(self.t, self.u, where="post", lw=1)
        ax2.set_ylabel("u (applied)")
        ax2.set_xlabel("t (s)")
        ax1.set_title(f"{self.stats.solver}: {self.stats.n_friction_events} friction events")
        fig.tight_layout()
        return fig


# --------------------------------------------------------------------------------------------
# hybrid mode bookkeeping


@dataclass
class _Mode:
    key: tuple[int, ...]
    M: np.ndarray  # (N, N) augmented generator
    Lam: np.ndarray  # (n_stuck, N) holding torques of the stuck elements
    stuck: tuple[int, ...]
    Phi: np.ndarray  # (n_ev, N) event functions (>0 inside the mode)
    PhiM: np.ndarray
    ev_elem: tuple[int, ...]
    ev_kind: tuple[str, ...]
    stuck_mask: np.ndarray
    stuck_levels: np.ndarray
    stuck_vidx: np.ndarray  # velocity indices of the stuck elements
    sliding: tuple  # (velocity index, sign, generator row, acceleration scale) per sliding element
    ev_to: tuple = ()  # per event row: the contact state it switches to (None: a friction event)
    grids: dict = field(default_factory=dict)
    taylors: dict = field(default_factory=dict)

    def __post_init__(self):
        self.n_ev = self.Phi.shape[0]
        self.PhiPhiM_T = np.vstack([self.Phi, self.PhiM]).T.copy()
        self.Phi_T = self.Phi.T.copy()
        self.absPhi, self.absPhiM = np.abs(self.Phi), np.abs(self.PhiM)
        self.stuck_levels_list = self.stuck_levels.tolist()


class _Hybrid:
    """Augmented plant ``z = [x, (y_lag), u, D, D', 1]`` and its modes.

    A mode key is one entry per friction element (0 stuck, +-1 sliding that way) followed by one per
    gear-backlash element (+-1 in contact on that side, 0 apart)."""

    def __init__(self, plant: LinearPlant, friction: bool, sensor_lag: float | None, max_substep, A=None):
        A, B, C = plant.A if A is None else A, plant.B, plant.C
        if B.shape[1] != 1 or C.shape[0] != 1:
            raise ValueError("simulate() handles SISO plants (one input column, one output row)")
        n = A.shape[0]
        na = n + (1 if sensor_lag else 0)
        self.n, self.na, self.N = n, na, na + 4
        self.iu, self.iD, self.id1, self.i1 = na, na + 1, na + 2, na + 3
        Aa = np.zeros((na, na))
        Aa[:n, :n] = A
        if sensor_lag:
            Aa[n, :n] = C[0] / sensor_lag
            Aa[n, n] = -1.0 / sensor_lag
        pad = lambda v: np.concatenate([np.asarray(v, float).ravel(), np.zeros(na - n)])  # noqa: E731
        Ed = pad(plant.E_disturbance) if plant.E_disturbance is not None else np.zeros(na)
        self.F_base = np.zeros((na, self.N))
        self.F_base[:, :na] = Aa
        self.F_base[:, self.iu] = pad(B[:, 0])
        self.F_base[:, self.iD] = Ed
        # a zero level exerts no torque at any velocity; kept, its stuck test |λ| <= 0 would divide by 0
        self.elements = tuple(e for e in plant.friction if e.level > 0) if friction else ()
        self.cols = np.array([pad(e.column) for e in self.elements]).reshape(len(self.elements), na)
        self.vidx = np.array([e.velocity_index for e in self.elements], int)
        self.levels = np.array([float(e.level) for e in self.elements])
        contacts = tuple(g for g in plant.gear_backlash if g.width > 0)
        self.contacts = contacts
        self.nf = len(self.elements)
        self.gdef = np.array([pad(g.deflection) for g in contacts]).reshape(len(contacts), na)
        self.gcol = np.array([pad(g.torque_column()) for g in contacts]).reshape(len(contacts), na)
        self.ghalf = np.array([0.5 * float(g.width) for g in contacts])
        self.C = C[0]
        self.lag = sensor_lag
        self._modes: dict[tuple[int, ...], _Mode] = {}
        self._cands: dict[tuple, list] = {}  # candidate modes per option pattern, fewest sliding first
        if max_substep:
            self.h_max = max_substep
        else:
            rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if n else 0.0
            if sensor_lag:
                rho = max(rho, 1.0 / sensor_lag)
            self.h_max = 0.5 / rho if rho > 0 else np.inf
        self.n_expm = 0

    # ---- modes
    def mode(self, key: tuple[int, ...]) -> _Mode:
        m = self._modes.get(key)
        if m is None:
            m = self._modes[key] = self._build(key)
        return m

    def _build(self, key):
        na, N, nf = self.na, self.N, self.nf
        F = self.F_base.copy()
        for j, s in enumerate(key[nf:]):
            # A holds the spring in contact: remove b/2 of its deflection there, all of it apart
            if s:
                F[:, self.i1] -= s * self.ghalf[j] * self.gcol[j]
            else:
                F[:, :na] -= np.outer(self.gcol[j], self.gdef[j])
        key_f = key[:nf]
        for i, s in enumerate(key_f):
            if s:
                F[:, self.i1] -= s * self.levels[i] * self.cols[i]
        stuck = tuple(i for i, s in enumerate(key_f) if s == 0)
        Lam = np.zeros((0, N))
        if stuck:
            ES = self.cols[list(stuck)].T  # (na, ns)
            PS = np.zeros((len(stuck), na))
            PS[np.arange(len(stuck)), self.vidx[list(stuck)]] = 1.0
            G = PS @ ES
            Gi = np.linalg.inv(G)
            Lam = -Gi @ PS @ F
            F = F + ES @ Lam  # projection: stuck velocities have zero derivative
            F[self.vidx[list(stuck)], :] = 0.0
        M = np.zeros((N, N))
        M[:na] = F
        M[self.iD, self.id1] = 1.0
        rows, elem, kind, to = [], [], [], []
        for i, s in enumerate(key_f):
            if s:
                r = np.zeros(N)
                r[self.vidx[i]] = s
                rows.append(r)
                elem.append(i)
                kind.append("v")
                to.append(None)
        for j, i in enumerate(stuck):
            for sg in (1.0, -1.0):  # level - lambda > 0 and level + lambda > 0
                r = -sg * Lam[j].copy()
                r[self.i1] += self.levels[i]
                rows.append(r)
                elem.append(i)
                kind.append("f")
                to.append(None)
        for j, s in enumerate(key[nf:]):
            # in contact on side s: s delta - b/2 > 0 (then apart); apart: b/2 - sg delta > 0 (then sg)
            for sg in (s,) if s else (1, -1):
                r = np.zeros(N)
                r[:na] = sg * self.gdef[j] * (1 if s else -1)
                r[self.i1] = -self.ghalf[j] if s else self.ghalf[j]
                rows.append(r)
                elem.append(nf + j)
                kind.append("c")
                to.append(0 if s else sg)
        Phi = np.array(rows).reshape(len(rows), N)
        mask = np.array([s == 0 for s in key_f], bool)
        sliding = tuple(
            (int(self.vidx[i]), s, M[self.vidx[i]], abs(self.cols[i, self.vidx[i]]) * self.levels[i] + 1e-300)
            for i, s in enumerate(key_f)
            if s
        )
        return _Mode(
            key,
            M,
            Lam,
            stuck,
            Phi,
            Phi @ M,
            tuple(elem),
            tuple(kind),
            mask,
            self.levels[list(stuck)],
            self.vidx[list(stuck)],
            sliding,
            tuple(to),
        )

    def grid(self, mode: _Mode, L: float):
        """``(n_sub, h, [I; E(h); ...; E(n_sub h)], E(L), W)`` for an interval of length ``L``;
        ``W`` stacks ``[Phi; Phi M] E(k h)``: all event values and slopes on the grid at once."""
        g = mode.grids.get(L)
        if g is None:
            n_sub = max(1, int(np.ceil(L / self.h_max - 1e-9))) if mode.n_ev else 1
            h = L / n_sub
            E = expm_small(mode.M * h)
            self.n_expm += 1
            blocks = [np.eye(self.N), E]
            for _ in range(n_sub - 1):
                blocks.append(E @ blocks[-1])
            Bk = np.array(blocks)
            N = self.N
            W = (mode.PhiPhiM_T.T @ Bk).reshape(-1, N)
            # quick test: event values at all grid points and both tangents of every substep
            # positive => no event in the interval (a subset of the full test below)
            Ph, PhM = mode.Phi, mode.PhiM
            Q = np.concatenate(
                [
                    (Ph @ Bk).reshape(-1, N),
                    ((Ph + h * PhM) @ Bk[:-1]).reshape(-1, N),
                    ((Ph - h * PhM) @ Bk[1:]).reshape(-1, N),
                ]
            )
            g = mode.grids[L] = (n_sub, h, Bk.reshape(-1, N), blocks[-1], W, Q)
        return g

    def taylor(self, mode: _Mode, h: float) -> np.ndarray:
        ts = mode.taylors.get(h)
        if ts is None:
            ts = mode.taylors[h] = _taylor_stack(mode.M, h)
        return ts

    # ---- consistency
    def consistent_violation(self, key, z) -> float:
        """0 when ``key`` is a consistent mode at ``z`` (stuck torques within levels, sliding-from-
        rest elements accelerating the way they slide), else a positive violation measure."""
        m = self._modes.get(key) or self.mode(key)
        viol = 0.0
        for lam, lev in zip((m.Lam @ z).tolist(), m.stuck_levels_list, strict=True):
            e = abs(lam) - lev
            if e > 0.0:
                viol += e / lev
        for v, s, row, scale in m.sliding:
            if z[v] == 0.0:
                a = s * (row @ z)
                if a < 0:  # relative to the deceleration the friction level alone gives
                    viol += -a / scale
        return viol

    def contact_state(self, z) -> tuple[int, ...]:
        """Contact part of the mode key at ``z`` from the deflections (on a boundary: apart)."""
        if not self.contacts:
            return ()
        d = self.gdef @ z[: self.na]
        return tuple(
            int(np.sign(v) if abs(v) > h else 0) for v, h in zip(d.tolist(), self.ghalf, strict=True)
        )

    def resolve(self, z, forced: dict[int, tuple[int, ...]] | None = None, contact=None) -> tuple[int, ...]:
        """The consistent mode at ``z``; friction elements with ``v == 0`` are free (stuck
        preferred); ``contact``: the gear-backlash part (default: from the deflections)."""
        forced = forced or {}
        contact = self.contact_state(z) if contact is None else tuple(contact)
        opts = []
        for i in range(len(self.elements)):
            v = z[self.vidx[i]]
            if i in forced:
                opts.append(forced[i])
            elif v == 0.0:
                opts.append((0, 1, -1))
            else:
                opts.append((1 if v > 0 else -1,))
        ck = (tuple(opts), contact)
        cands = self._cands.get(ck)
        if cands is None:
            cands = self._cands[ck] = [
                k + contact for k in sorted(itertools.product(*opts), key=lambda k: sum(1 for s in k if s))
            ]
        best, best_v = None, np.inf
        for key in cands:
            v = self.consistent_violation(key, z)
            if v <= 1e-12:
                return key
            if v < best_v:
                best, best_v = key, v
        return best


_HYBRID_CACHE: dict[tuple, tuple] = {}
_HYBRID_CACHE_SIZE = 32


def _plant_fingerprint(plant: LinearPlant) -> tuple:
    fr = tuple((e.name, e.velocity_index, float(e.level), np.array(e.column, float)) for e in plant.friction)
    Ed = None if plant.E_disturbance is None else plant.E_disturbance.copy()
    gb = tuple(
        (float(g.width), float(g.stiffness), np.array(g.deflection, float), np.array(g.column, float))
        for g in plant.gear_backlash
    )
    return plant.A.copy(), plant.B.copy(), plant.C.copy(), Ed, fr, gb


def _same_fingerprint(a: tuple, b: tuple) -> bool:
    def eq(x, y):
        if isinstance(x, tuple):
            return (
                isinstance(y, tuple) and len(x) == len(y) and all(eq(u, v) for u, v in zip(x, y, strict=True))
            )
        if x is None or y is None:
            return x is y
        if isinstance(x, np.ndarray):
            return isinstance(y, np.ndarray) and x.shape == y.shape and bool(np.array_equal(x, y))
        return x == y

    return eq(a, b)


def _hybrid_for(plant: LinearPlant, friction: bool, sensor_lag, max_substep) -> _Hybrid:
    """The plant's :class:`_Hybrid`, reused from an earlier call on the same (unchanged) plant
    object: its modes, exponentials and Taylor stacks are functions of the plant alone, so reuse
    gives the same bits."""
    key = (id(plant), bool(friction), sensor_lag, max_substep)
    hit = _HYBRID_CACHE.get(key)
    if hit is not None:
        ref, fp, hyb = hit
        if ref() is plant and _same_fingerprint(fp, _plant_fingerprint(plant)):
            return hyb
    hyb = _Hybrid(plant, friction, sensor_lag, max_substep)
    try:
        ref = weakref.ref(plant)
    except TypeError:
        return hyb
    if len(_HYBRID_CACHE) >= _HYBRID_CACHE_SIZE:
        _HYBRID_CACHE.pop(next(iter(_HYBRID_CACHE)))
    _HYBRID_CACHE[key] = (ref, _plant_fingerprint(plant), hyb)
    return hyb


# duty resolution of the coast-mode PWM model: real duty is quantised, and 10 bits bound the distinct
# dynamics of a run (one set of exponentials each) at a mean-voltage error below Vs / 2048
PWM_DUTY_LEVELS = 1024


def pwm_coast_state(plant: LinearPlant) -> int:
    """The state whose damping a coasting PWM bridge scales (:attr:`LoopOptions.pwm_coast`): the one
    state the input drives, a motor speed with its back-EMF in ``A`` (a voltage input, the armature
    inductance neglected). ValueError says why a plant has none (a current state, a current amplifier),
    as a phrase that follows the field's name ("needs ...")."""
    rows = np.flatnonzero(plant.B[:, 0])
    if rows.size != 1:
        raise ValueError(
            f"needs the input to drive one state, the motor speed (a voltage input, armature "
            f"inductance neglected); B drives {rows.size}"
        )
    j = int(rows[0])
    if not plant.A[j, j] < 0:
        raise ValueError(
            f"needs back-EMF damping on the state the input drives, x{j + 1}: A[{j}][{j}] is "
            f"{plant.A[j, j]:g}, not negative"
        )
    speeds = {e.velocity_index for e in plant.friction}
    if speeds and j not in speeds:
        raise ValueError(
            f"needs the input to drive a motor speed; it drives x{j + 1}, which no friction "
            "element has as its velocity (an armature current?)"
        )
    return j


class _Coast:
    """The plant's hybrids under coast-mode PWM (:attr:`LoopOptions.pwm_coast`), one per duty level:
    the back-EMF acts only while the bridge conducts, so the damping ``A[j, j]`` of the driven state
    is scaled by ``1 - pwm_coast (1 - D)``."""

    def __init__(self, base: _Hybrid, plant: LinearPlant, loop: LoopOptions, max_substep):
        try:
            self.j = pwm_coast_state(plant)
        except ValueError as exc:
            raise ValueError(f"pwm_coast {exc}") from None
        self.base, self.plant = base, plant
        self.c, self.vs = float(loop.pwm_coast), float(loop.pwm_supply)
        # the base's event grid: the variants only lower one damping term
        self.args = (loop.friction, loop.sensor_lag, max_substep or base.h_max)
        self.content = (_content_key(plant), bool(loop.friction), loop.sensor_lag, max_substep, self.c)
        self.used: dict[_Hybrid, int] = {}  # variant -> its exponential count when first used here

    def hybrid(self, u: float) -> _Hybrid:
        level = min(round(abs(u) / self.vs * PWM_DUTY_LEVELS), PWM_DUTY_LEVELS)
        if level == PWM_DUTY_LEVELS:
            return self.base
        key = (self.content, level)
        h = _COAST_CACHE.get(key)
        if h is None:
            if len(_COAST_CACHE) >= _COAST_CACHE_SIZE:
                _COAST_CACHE.pop(next(iter(_COAST_CACHE)))
            A = self.plant.A.copy()
            A[self.j, self.j] *= 1.0 - self.c * (1.0 - level / PWM_DUTY_LEVELS)
            h = _COAST_CACHE[key] = _Hybrid(self.plant, *self.args, A=A)
        if h not in self.used:
            self.used[h] = h.n_expm
        return h

    def n_expm(self) -> int:
        """Exponentials the variants computed in this run."""
        return sum(h.n_expm - n0 for h, n0 in self.used.items())


# variants by plant content: a fit replays equal plants (new objects) many times
_COAST_CACHE: dict[tuple, _Hybrid] = {}
_COAST_CACHE_SIZE = 2 * PWM_DUTY_LEVELS  # some 40 kB each with their grids


def _content_key(plant: LinearPlant) -> tuple:
    """:func:`_plant_fingerprint` as a hashable key (arrays as shape and bytes)."""

    def key(x):
        if isinstance(x, tuple):
            return tuple(key(v) for v in x)
        return (x.shape, x.tobytes()) if isinstance(x, np.ndarray) else x

    return key(_plant_fingerprint(plant))


def expm_small(A: np.ndarray) -> np.ndarray:
    """``exp(A)`` for small dense matrices by scaling and squaring of a degree-18 Taylor series.

    Pure numpy: scipy's Pade code calls LAPACK, whose threading costs milliseconds on 9x9 matrices
    when cores are shared. Truncation error below ``1e-20 ||A||`` before squaring.
    """
    nrm = float(np.max(np.sum(np.abs(A), axis=0))) if A.size else 0.0
    s = max(0, int(np.ceil(np.log2(nrm / 0.25)))) if nrm > 0.25 else 0
    X = A / (2.0**s)
    n = A.shape[0]
    eye = np.eye(n)
    E = eye
    for k in range(18, 0, -1):  # Horner: I + X/1 (I + X/2 (I + ...))
        E = eye + (X @ E) / k
    for _ in range(s):
        E = E @ E
    return E


def _taylor_stack(M: np.ndarray, h: float) -> np.ndarray:
    """``[I; M h; (M h)^2/2!; ...]`` down to terms below ``1e-17`` of the largest: for ``s <= h``
    the exact solution is ``z(s) = sum_k (s/h)^k (Mh)^k/k! z`` summed to machine precision."""
    N = M.shape[0]
    terms = [np.eye(N)]
    X = M * h
    peak, small = 1.0, 0
    for k in range(1, 200):
        terms.append(terms[-1] @ X / k)
        a = float(np.abs(terms[-1]).sum(axis=0).max())
        peak = max(peak, a)
        small = small + 1 if a <= 1e-17 * peak else 0
        if small >= 2 or a == 0.0:
            return np.vstack(terms)
    raise RuntimeError("Taylor series did not converge; lower Exact(max_substep=...)")


_SIG = np.linspace(0.0, 1.0, 17)
_SIG_POW = _SIG[:, None] ** np.arange(121)
_K = np.arange(200.0)  # exponents and derivative factors of the Taylor polynomials


def _horner(x: float, c: list) -> float:
    """``sum_k c[k] x^k`` in plain floats, in numpy ``polyval``'s order (same bits, no array overhead
    inside ``brentq``)."""
    r = c[-1]
    for a in c[-2::-1]:
        r = a + r * x
    return r


def _bracketed_root(c: list, a: float, b: float, pa: float, pb: float) -> float:
    """Root in ``[a, b]`` of the polynomial ``c`` (ascending) with ``pa = p(a) > 0 > pb = p(b)``:
    Newton steps on ``p`` and ``p'`` by one Horner pass, kept inside the shrinking bracket
    (bisection otherwise), until a step is below ``1e-16 + 2e-16 |x|``."""
    x = a + pa * (b - a) / (pa - pb)  # secant start
    for _ in range(200):
        p, dp = c[-1], 0.0
        for ck in c[-2::-1]:
            dp = dp * x + p
            p = p * x + ck
        if p == 0.0:
            return x
        if p > 0.0:
            a = x
        else:
            b = x
        xn = x - p / dp if dp != 0.0 else 0.5 * (a + b)
        if not a <= xn <= b:
            xn = 0.5 * (a + b)
        if abs(xn - x) <= 1e-16 + 2e-16 * abs(x) or b - a <= 1e-16 + 2e-16 * abs(x):
            return xn
        x = xn
    return x


def _earliest_root(C: np.ndarray):
    """Earliest ``(sigma, j)`` in (0, 1] where polynomial ``j`` (coefficients ``C[:, j]``,
    ascending, positive just after 0) reaches 0, or None."""
    K = C.shape[0]
    P = _SIG_POW[:, :K]
    dC = C[1:] * _K[1:K, None]
    g = P @ C
    dg = P[:, : K - 1] @ dC
    ga, gb, da, db = g[:-1], g[1:], dg[:-1], dg[1:]
    if g[1:].min() > 0:  # no sign change: only a dip (slope - then +) can hide a root
        dips = (da < 0) & (db > 0)
        if not dips.any():
            return None
    h = _SIG[1]
    cross = (ga > 0) & (gb <= 0)
    dip = (ga > 0) & (gb > 0) & (da < 0) & (db > 0) & (np.minimum(ga + da * h, gb - db * h) < 0)
    cand = cross | dip
    if not cand.any():
        return None
    best = None
    for p, j in zip(*np.nonzero(cand), strict=True):
        a, b = _SIG[p], _SIG[p + 1]
        if best is not None and a >= best[0]:
            continue
        c = C[:, j].tolist()
        if not cross[p, j]:
            sm = brentq(_horner, a, b, args=(dC[:, j].tolist(),), xtol=1e-16, rtol=1e-15)
            fm = _horner(sm, c)
            if fm > 0:
                continue
            b, gb_ = sm, fm
        else:
            gb_ = gb[p, j]
        s = _bracketed_root(c, a, b, ga[p, j], gb_) if gb_ < 0 else b
        if best is None or s < best[0]:
            best = (s, int(j))
    return best


# --------------------------------------------------------------------------------------------


class _Run:
    """One simulation: integrates the hybrid plant interval by interval and logs events."""

    def __init__(self, hyb: _Hybrid, dist, record: bool):
        self.h = hyb
        self.dist = dist
        self.events: list[FrictionEvent] = []
        self.n_events = 0
        self.n_stick = 0
        self.n_contact = 0
        # (t, z, mode key, hybrid): the hybrid changes with the duty under pwm_coast
        self.pieces: list[tuple[float, np.ndarray, tuple, _Hybrid]] | None = [] if record else None

    def _log(self, old, new, t):
        nf = self.h.nf
        if old[nf:] != new[nf:]:
            self.n_contact += 1
        old, new = old[:nf], new[:nf]
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            if a == b:
                continue
            kind = "stick" if b == 0 else ("breakaway" if a == 0 else "reversal")
            if b == 0:
                self.n_stick += 1
            self.events.append(FrictionEvent(float(t), self.h.elements[i].name, kind))
        if old != new:
            self.n_events += 1

    def event(self, z, mode: _Mode, row: int, t: float):
        h = self.h
        i = mode.ev_elem[row]
        forced = {}
        contact = mode.key[h.nf :]
        if mode.ev_kind[row] == "c":
            # the spring torque is continuous across the switch: the friction modes stay consistent
            contact = contact[: i - h.nf] + (mode.ev_to[row],) + contact[i - h.nf + 1 :]
            forced = {e: (s,) for e, s in enumerate(mode.key[: h.nf])}
        elif mode.ev_kind[row] == "v":
            z[h.vidx[i]] = 0.0
        else:
            lam = mode.Lam[mode.stuck.index(i)] @ z
            forced[i] = (-1 if lam > 0 else 1,)
        key = h.resolve(z, forced, contact)
        self._log(mode.key, key, t)
        new = h.mode(key)
        z[new.stuck_vidx] = 0.0
        if self.pieces is not None:
            self.pieces.append((t, z.copy(), key, h))
        return z, new

    def check_inputs(self, z, mode: _Mode, t: float):
        """After an input jump: keep the mode if still consistent, else resolve it."""
        if self.pieces is not None:
            self.pieces.append((t, z.copy(), mode.key, self.h))
        if not mode.stuck or np.all(np.abs(mode.Lam @ z) <= mode.stuck_levels):
            return mode
        key = self.h.resolve(z, contact=mode.key[self.h.nf :])
        self._log(mode.key, key, t)
        new = self.h.mode(key)
        z[new.stuck_vidx] = 0.0
        if self.pieces is not None:
            self.pieces[-1] = (t, z.copy(), key, self.h)
        return new

    # ---- exact strategy
    def advance_exact(self, z, mode: _Mode, t0: float, L: float, check: bool = True, quick: bool = True):
        """Advance ``L`` s from ``t0``; ``check``: first make sure a stuck mode still holds after
        an input jump (done here, after the quick test, because that test covers it); ``quick``
        False: the caller already found that the quick test fails."""
        hyb = self.h
        N = hyb.N
        g = mode.grids.get(L) or hyb.grid(mode, L)
        if not mode.n_ev or (quick and (g[5] @ z).min() > 0):
            return g[3] @ z, mode
        if check and mode.stuck:
            new = self.check_inputs(z, mode, t0)
            if new is not mode:
                mode = new
                g = mode.grids.get(L) or hyb.grid(mode, L)
        pos = 0
        while True:
            n_sub, hstep, stack, EL, W = g[:5]
            ne = mode.n_ev
            m = n_sub - pos
            GD = (W[: (m + 1) * 2 * ne] @ z).reshape(m + 1, 2 * ne)  # row 0 at z itself
            Gb = GD[1:, :ne]
            D = GD[:, ne:]
            dip = (D[:-1] < 0) & (D[1:] > 0)
            if Gb.min() > 0 and not dip.any():  # the common case: nothing near an event
                z = EL @ z if pos == 0 else stack[m * N : (m + 1) * N] @ z
                break
            Ga, Da, Db = GD[:-1, :ne], D[:-1], D[1:]
            # sign change, or a dip between two positive values that the tangents say may cross 0
            flag = (Gb < 0) | ((Ga > 0) & (Gb == 0))
            flag |= dip & (np.minimum(Ga + Da * hstep, Gb - Db * hstep) < 0)
            rows = flag.any(axis=1)
            if not rows.any():
                z = stack[m * N : (m + 1) * N] @ z
                break
            i = int(np.argmax(rows))
            z, mode = self._fine(stack[i * N : (i + 1) * N] @ z, mode, t0 + (pos + i) * hstep, hstep)
            pos += i + 1
            if pos >= n_sub:
                break
            g = mode.grids.get(L) or hyb.grid(mode, L)
        if mode.stuck:
            z[mode.stuck_vidx] = 0.0
        return z, mode

    def _fine(self, z, mode: _Mode, ta: float, L: float):
        N = self.h.N
        done = 0.0
        guard = 0
        while L - done > 1e-13 * L:
            guard += 1
            if guard > 10000:
                raise RuntimeError(f"friction events accumulate (Zeno) near t = {ta + done:.6g} s")
            rem = L - done
            TS = mode.taylors.get(L)
            if TS is None:
                TS = self.h.taylor(mode, L)
            V = (TS @ z).reshape(-1, N)
            if done:  # (rem / L)**k is exactly 1 on the first pass
                V *= ((rem / L) ** _K[: V.shape[0]])[:, None]
            if not mode.n_ev:
                z = V.sum(axis=0)
                break
            g0 = mode.Phi @ z
            if g0.min() <= 0:
                az = np.abs(z)
                tol = 1e-12 * (mode.absPhi @ az + 1e-300)
                # a row sitting at 0 may start with a round-off slope (just broken away): only a
                # clearly negative slope means the mode is already left
                dtol = 1e-9 * (mode.absPhiM @ az + 1e-300)
                neg = np.flatnonzero((g0 < -tol) | ((g0 <= 0) & (mode.PhiM @ z < -dtol)))
                if neg.size:  # missed or inherited sign: resolve here
                    z, mode = self.event(z, mode, int(neg[0]), ta + done)
                    continue
            hit = _earliest_root(V @ mode.Phi_T)
            if hit is None:
                z = V.sum(axis=0)
                break
            best, best_row = hit
            z = (best ** _K[: V.shape[0]]) @ V
            done += best * rem
            z, mode = self.event(z, mode, best_row, ta + done)
        return z, mode

    # ---- stiff strategy
    def advance_stiff(self, z, mode: _Mode, t0: float, L: float, opts: Stiff):
        hyb = self.h
        na = hyb.na
        t, t1 = t0, t0 + L
        u = z[hyb.iu]
        dist = self.dist
        guard = 0
        while t1 - t > 1e-13 * max(L, 1e-300):
            guard += 1
            if guard > 10000:
                raise RuntimeError(f"friction events accumulate (Zeno) near t = {t:.6g} s")
            Mx, Mw, Phi = mode.M[:na, :na], mode.M[:na, na:], mode.Phi

            def w(tt, u=u):
                return np.array([u, dist(tt), 0.0, 1.0])

            def rhs(tt, x, Mx=Mx, Mw=Mw):
                return Mx @ x + Mw @ w(tt)

            evs = []
            for j in range(Phi.shape[0]):

                def ev(tt, x, j=j, Phi=Phi):
                    return Phi[j, :na] @ x + Phi[j, na:] @ w(tt)

                ev.terminal, ev.direction = True, -1
                evs.append(ev)
            kw = {"jac": Mx} if opts.method in ("Radau", "BDF", "LSODA") else {}
            sol = solve_ivp(
                rhs,
                (t, t1),
                z[:na],
                method=opts.method,
                rtol=opts.rtol,
                atol=opts.atol,
                events=evs or None,
                **kw,
            )
            if sol.status == -1:
                raise RuntimeError(f"solve_ivp failed: {sol.message}")
            hit = [(te[0], j) for j, te in enumerate(sol.t_events or []) if te.size]
            if not hit:
                z[:na] = sol.y[:, -1]
                t = t1
                break
            te, j = min(hit)
            z[:na] = sol.y_events[j][0]
            z[hyb.iD] = dist(te)
            z, mode = self.event(z, mode, j, te)
            t = te
        if mode.stuck:
            z[mode.stuck_vidx] = 0.0
        return z, mode


# --------------------------------------------------------------------------------------------


def _disturbance(disturbance):
    """(callable d(t), breakpoints, affine(t) or None) for the supported disturbance forms."""
    if disturbance is None:
        disturbance = 0.0
    if np.isscalar(disturbance):
        d = float(disturbance)
        return (lambda t: d), (), (lambda t: (d, 0.0))
    if hasattr(disturbance, "affine") and hasattr(disturbance, "breakpoints"):
        return (lambda t: float(disturbance(t))), tuple(disturbance.breakpoints), disturbance.affine
    if callable(disturbance):
        return (lambda t: float(disturbance(t))), (), None
    raise TypeError("disturbance must be a float, a Step/Ramp reference, or a callable t -> N·m")


def simulate(
    plant: LinearPlant,
    controller,
    reference,
    t_final: float,
    *,
    loop: LoopOptions | None = None,
    x0=None,
    solver=None,
    output_dt: float | None = None,
) -> Solution:
    """Simulate the sampled-data loop: continuous plant with sticking friction, digital controller.

    Parameters
    ----------
    plant : LinearPlant or control.StateSpace
        SISO plant ``y = C x``; its ``friction`` elements act unless ``loop.friction`` is False.
    controller
        Object with ``T`` (s), ``initial_state(y0)`` and ``step(state, y, r) -> (u, next_state)``.
        It runs at ``t = kT`` on the measured ``y(kT)`` and ``r(kT)``.
    reference : callable
        ``r(t)``, e.g. a :mod:`servosynth.verification.references` object.
    t_final : float
        End time, s; rounded down to a whole number of samples.
    loop : LoopOptions, optional
        The measurement and command chain, the disturbance and whether friction acts (default: none of
        the chain, no disturbance, friction on).
    x0 : array, optional
        Initial plant state (zeros by default). A zero velocity starts stuck if it can.
    solver : Exact or Stiff, optional
        Integration strategy (default :class:`Exact`, or :class:`Stiff` for a general disturbance).
    output_dt : float, optional
        If given, ``Solution.t`` is ``arange(0, K T, output_dt)`` with the exact intersample state.

    Returns
    -------
    Solution
    """
    wall0 = time.perf_counter()
    plant = as_plant(plant)
    loop = loop or LoopOptions()
    sensor_lag = loop.sensor_lag
    T = float(controller.T)
    d_cmp = float(loop.computational_delay)
    if not 0.0 <= d_cmp < T:
        raise ValueError("computational_delay must lie in [0, T)")
    dist, breaks, affine = _disturbance(loop.disturbance)
    if solver is None:
        solver = Exact() if affine is not None else Stiff()
    if isinstance(solver, Exact) and affine is None:
        raise ValueError("Exact() needs a constant, Step or Ramp disturbance; use solver=Stiff()")
    hyb = _hybrid_for(plant, loop.friction, sensor_lag, getattr(solver, "max_substep", None))
    coast = _Coast(hyb, plant, loop, getattr(solver, "max_substep", None)) if loop.pwm_coast else None
    n_expm0 = hyb.n_expm
    record = output_dt is not None
    run = _Run(hyb, dist, record=record)
    n, na, N = hyb.n, hyb.na, hyb.N
    K = int(np.floor(t_final / T + 1e-9))

    z = np.zeros(N)
    if x0 is not None:
        z[:n] = np.asarray(x0, float).ravel()
    if sensor_lag:
        z[n] = hyb.C @ z[:n]
    z[hyb.i1] = 1.0
    z[hyb.iD], z[hyb.id1] = affine(0.0) if affine is not None else (dist(0.0), 0.0)
    key0 = hyb.resolve(z)
    run._log(tuple(1 for _ in key0), key0, 0.0)
    run.events.clear()
    run.n_events = 0
    run.n_contact = 0
    mode = hyb.mode(key0)
    z[mode.stuck_vidx] = 0.0

    # intervals in one sample: [0, d) with the old command, [d, T) with the new one
    offsets = [0.0, d_cmp] if d_cmp > 0 else [0.0]
    lengths = [d_cmp, T - d_cmp] if d_cmp > 0 else [T]
    brk = sorted(b for b in breaks if 0.0 < b < K * T)

    Cz = np.concatenate([hyb.C, np.zeros(N - n)])
    ts = np.arange(K + 1) * T
    xs = np.empty((K + 1, n))
    ymeas = np.empty(K + 1)
    ucmd = np.empty(K + 1)
    uapp = np.empty(K + 1)
    rs = np.asarray(reference(ts), float) * np.ones(K + 1)
    stuck_s = np.zeros((K + 1, len(hyb.elements)), bool)
    r_list = rs.tolist()  # plain floats for the controller's arithmetic (same bits, less overhead)
    cstate = None
    u_prev = 0.0
    exact = isinstance(solver, Exact)
    measured = bool(loop.sensor_noise or loop.adc_step)
    noise = loop.noise(K + 1)
    chain, play = loop.has_command_chain, 0.0

    def advance(z, mode, ta, L):
        # split at disturbance breakpoints (where the affine piece changes)
        tb = ta + L
        cuts = [b for b in brk if ta < b < tb - 1e-12]
        for c in cuts + [tb]:
            if exact:
                z, mode = run.advance_exact(z, mode, ta, c - ta, check=False)
            else:
                z, mode = run.advance_stiff(z, mode, ta, c - ta, solver)
            if c != tb:
                z[hyb.iD], z[hyb.id1] = affine(c) if affine is not None else (dist(c), 0.0)
                mode = run.check_inputs(z, mode, c)
            ta = c
        return z, mode

    for k in range(K + 1):
        tk = k * T
        xs[k] = z[:n]
        stuck_s[k] = mode.stuck_mask
        ym = z[n] if sensor_lag else float(Cz @ z)
        if measured:
            ym = float(loop.measure(ym, noise[k]))
        ymeas[k] = ym
        if cstate is None:
            cstate = controller.initial_state(ym)
        u, cstate = controller.step(cstate, ym, r_list[k])
        ucmd[k] = u
        if chain:
            u, play = loop.command(u, play)
        uapp[k] = u
        if k == K:
            break
        for off, L in zip(offsets, lengths, strict=True):
            z[hyb.iu] = u_prev if (off == 0.0 and d_cmp > 0) else u
            if coast is not None:
                h = coast.hybrid(z[hyb.iu])
                if h is not run.h:
                    run.h, mode = h, h.mode(mode.key)
            if not exact:
                z[hyb.iD] = dist(tk + off)
            if brk or not exact or record:
                if mode.stuck or record:
                    mode = run.check_inputs(z, mode, tk + off)
                z, mode = advance(z, mode, tk + off, L)
            else:
                z, mode = run.advance_exact(z, mode, tk + off, L)
        u_prev = u

    if output_dt is None:
        t_out, x_out, u_out, r_out, stuck_out = ts, xs, uapp, rs, stuck_s
    else:
        t_out = np.arange(0.0, K * T + 1e-9 * T, output_dt)
        starts = np.array([p[0] for p in run.pieces])
        idx = np.searchsorted(starts, t_out, side="right") - 1
        x_out = np.empty((t_out.size, n))
        u_out = np.empty(t_out.size)
        stuck_out = np.zeros((t_out.size, len(hyb.elements)), bool)
        cache: dict = {}
        for j, (tt, ip) in enumerate(zip(t_out, idx, strict=True)):
            t_p, z_p, key, h_p = run.pieces[max(ip, 0)]
            dt = tt - t_p
            m = h_p.mode(key)
            if exact and dt == 0.0:
                zt = z_p
            elif exact:
                ck = (id(h_p), key, round(dt, 12))
                E = cache.get(ck)
                if E is None:
                    E = cache[ck] = expm_small(m.M * dt)
                zt = E @ z_p
            else:
                zt = z_p.copy()
                if dt > 0:
                    sol = solve_ivp(
                        lambda s, x, m=m, u=z_p[hyb.iu]: (
                            m.M[:na, :na] @ x + m.M[:na, na:] @ np.array([u, dist(s), 0.0, 1.0])
                        ),
                        (t_p, tt),
                        z_p[:na],
                        method=solver.method,
                        rtol=solver.rtol,
                        atol=solver.atol,
                    )
                    zt[:na] = sol.y[:, -1]
            x_out[j] = zt[:n]
            u_out[j] = z_p[hyb.iu]
            stuck_out[j] = [s == 0 for s in key[: hyb.nf]]
        r_out = np.asarray(reference(t_out), float) * np.ones(t_out.size)

    n_sub = hyb.grid(hyb.mode(key0), lengths[-1])[0] if exact else 0
    stats = SimulationStats(
        solver=solver.name,
        n_samples=K + 1,
        n_friction_events=run.n_events,
        n_stick_intervals=run.n_stick,
        n_matrix_exponentials=hyb.n_expm - n_expm0 + (coast.n_expm() if coast else 0),
        substeps_per_interval=n_sub,
        wall_time_s=time.perf_counter() - wall0,
        n_contact_events=run.n_contact,
    )
    return Solution(
        t=t_out,
        x=x_out,
        y=x_out @ hyb.C,
        u=u_out,
        r=r_out,
        sample_times=ts,
        stats=stats,
        u_command=ucmd,
        y_measured=ymeas,
        stuck=stuck_out,
        events=tuple(run.events),
        friction_names=tuple(e.name for e in hyb.elements),
        state_names=tuple(plant.state_names),
        T=T,
        computational_delay=d_cmp,
    )


def __getattr__(name):
    # simulate_batch lives in lockstep.py (it builds on this module); still importable from here
    if name == "simulate_batch":
        from servosynth.verification.lockstep import simulate_batch

        return simulate_batch
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
