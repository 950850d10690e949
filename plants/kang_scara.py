"""Berkeley/NSK two-link direct-drive SCARA (Kang, Horowitz, Leitmann, Table 1) and its parasitic dynamics.

C. G. Kang, R. Horowitz, G. Leitmann, "Robust Deterministic Control for Robotic Manipulators with
Uncertainties". Joint angles are relative (θ2 is the elbow angle from the extended arm), torques in N·m.

Mass distribution (which body carries what):

- link 1 (rotates with θ1): base-motor rotor, base link, the elbow motor's stator inertia and the whole
  elbow-motor mass (12 kg) at the elbow, r = l1 (its rotor's centre lies on the elbow axis, so its
  translation belongs to link 1 as well);
- link 2 (rotates with θ1 + θ2): elbow-motor rotor inertia, second link, the payload at the tip (r = l2).
  A payload lighter than 6.81 kg keeps the same shape, so its inertia about its c.g. scales with its mass.

Gravity is absent (horizontal arm). Coulomb friction 5.7 and 0.9 N·m; viscous friction is not in the
paper (zero by default).

Parasitic dynamics. The paper's identified transfer functions are in its reference [10] (Kang, Kao, Boals,
Horowitz 1988), which we do not have; the paper states only their orders (first-order actuators,
third-order position sensors, seventh- and tenth-order velocity sensors for the base and second axis)
and μ = 7.55e-4 s, the inverse of the smallest real-part magnitude among their eigenvalues, i.e. every
parasitic pole has |Re λ| ≥ 1/μ. :func:`surrogate_parasitics` ships two documented surrogates that satisfy
exactly these statements (unit DC gain, no zeros, the stated orders, the slowest pole of every block at
real part −1/μ) and differ in where the other poles go:

- ``"butterworth"`` (default): the maximally flat pattern of each block's order. Each block then has DC
  group delay μ (for a Butterworth filter it equals 1/(smallest |Re|)), so the loop sees about 2μ of
  delay in each velocity path (actuator + velocity sensor).
- ``"repeated"``: every pole at exactly −1/μ, ``1/(μ s + 1)^n``. Among all-pole unit-DC-gain blocks whose
  poles have |Re λ| ≥ 1/μ it has the most phase lag at every frequency: a real pole at −a lags by
  atan(ω/a), which falls as a grows; a pair −σ ± jβ lags by atan((ω−β)/σ) + atan((ω+β)/σ), which falls
  as β grows (its β-derivative is ∝ 1/(1+((ω+β)/σ)²) − 1/(1+((ω−β)/σ)²) ≤ 0 for ω, β ≥ 0) and is
  2 atan(ω/σ) ≤ 2 atan(ωμ) at β = 0. So its lag n·atan(ωμ) bounds every such block's (a bound on
  phase, not on gain: a lightly damped pair can have more gain near its resonance). It is the worst
  case the paper's statement allows, with DC group delay nμ per block (8μ and 11μ in the base and
  second-axis velocity paths, actuator + sensor). It contradicts the paper's experiment: with it the
  Fig. 5 design is unstable at the real arm's μ (examples/kang_scara.md), so the identified blocks must
  lag less than this bound.

A spec may supply its own transfer functions instead (:class:`TransferFunction` lists of coefficients in s).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

MU_PAPER = 7.55e-4  # s, singular-perturbation parameter of the real Berkeley/NSK arm (paper, section 5)
DEFAULT_PATTERN = "butterworth"  # surrogate pole pattern (module docstring)


@dataclass(frozen=True)
class KangScaraParameters:
    """Table 1 of the paper (SI units). ``payload_mass`` is the payload currently held."""

    J_rotor1: float = 0.2675  # kg·m², rotor inertia of base motor
    I_link1: float = 0.360  # kg·m², base link inertia about its c.g.
    J_rotor2: float = 0.0077  # kg·m², rotor inertia of second motor
    J_stator2: float = 0.040  # kg·m², stator inertia of second motor
    I_link2: float = 0.051  # kg·m², second link inertia about its c.g.
    I_payload: float = 0.046  # kg·m², payload inertia about its c.g. (at payload_mass_max)
    m_motor1: float = 73.0  # kg, base motor mass (fixed to ground; does not enter M(θ))
    m_link1: float = 10.6  # kg
    m_motor2: float = 12.0  # kg, second motor mass, at the elbow
    m_link2: float = 4.85  # kg
    payload_mass_max: float = 6.81  # kg
    l1: float = 0.36  # m, base link length
    l2: float = 0.24  # m, second link length
    lc1: float = 0.139  # m, c.g. of base link from base motor axis
    lc2: float = 0.099  # m, c.g. of second link from second motor axis
    coulomb1: float = 5.7  # N·m, Coulomb friction of base axis
    coulomb2: float = 0.9  # N·m, Coulomb friction of second axis
    viscous1: float = 0.0  # N·m·s/rad (not in the paper)
    viscous2: float = 0.0  # N·m·s/rad (not in the paper)
    payload_mass: float = 0.0  # kg, payload held now, 0..payload_mass_max

    def replace(self, **changes) -> KangScaraParameters:
        return replace(self, **changes)


@dataclass(frozen=True)
class TransferFunction:
    """SISO ``G(s) = num(s)/den(s)``, coefficients highest power first, s in rad/s."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    exact_poles: tuple[complex, ...] | None = None  # the roots of den when known exactly (from_poles)

    def __post_init__(self):
        num = tuple(float(c) for c in np.trim_zeros(np.atleast_1d(np.asarray(self.num, float)), "f"))
        den = tuple(float(c) for c in np.trim_zeros(np.atleast_1d(np.asarray(self.den, float)), "f"))
        if not den:
            raise ValueError("denominator is zero")
        if len(num) > len(den):
            raise ValueError("transfer function must be proper")
        object.__setattr__(self, "num", num or (0.0,))
        object.__setattr__(self, "den", den)
        if self.exact_poles is not None:
            ep = tuple(complex(x) for x in self.exact_poles)
            if len(ep) != len(den) - 1:
                raise ValueError("exact_poles must list every root of den")
            object.__setattr__(self, "exact_poles", ep)

    @property
    def order(self) -> int:
        return len(self.den) - 1

    @property
    def poles(self) -> np.ndarray:
        # np.roots splits an n-fold root by ~eps^(1/n) (3 % for n = 10), which would move μ
        return np.array(self.exact_poles) if self.exact_poles is not None else np.roots(self.den)

    @property
    def zeros(self) -> np.ndarray:
        return np.roots(self.num) if len(self.num) > 1 else np.zeros(0)

    def zpk(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(zeros, poles, gain)`` with ``G(s) = gain·prod(s − z)/prod(s − p)``."""
        return self.zeros, self.poles, float(self.num[0] / self.den[0])

    def phase_lag(self, w) -> np.ndarray:
        """Continuous phase lag ``−arg G(jω)`` at ``w`` (rad/s), rad: a sum of per-factor angles."""
        s = 1j * np.atleast_1d(np.asarray(w, float))
        z, p, _ = self.zpk()
        lag = np.sum(np.angle(s[:, None] - p[None, :]), axis=1)
        return lag - np.sum(np.angle(s[:, None] - z[None, :]), axis=1)

    def frequency_response(self, w) -> np.ndarray:
        """``G(jω)`` at ``w`` (rad/s), evaluated from the factored form (exact for repeated poles)."""
        s = 1j * np.atleast_1d(np.asarray(w, float))
        z, p, k = self.zpk()
        return k * np.prod(s[:, None] - z[None, :], axis=1) / np.prod(s[:, None] - p[None, :], axis=1)

    @property
    def dc_gain(self) -> float:
        return float(self.num[-1] / self.den[-1])

    def normalized_state_space(self, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(Fn, bn, cn, dn)`` with ``μ ẏ = Fn y + bn w``, output ``cn y + dn w`` (Fn = μ A)."""
        A, B, C, D = self.state_space()
        return mu * A, mu * B, C, D

    def state_space(self, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` of ``G(scale·s)`` (every time constant times ``scale``).

        A cascade of first/second-order sections, each realised in its own frequency units, so that a
        10th-order sensor with 1e4 rad/s poles stays well conditioned (its companion form would not).
        """
        A, B, C, D = _cascade(self.zeros, self.poles, self.num[0] / self.den[0])
        return A / scale, B / scale, C, D

    @classmethod
    def from_poles(cls, poles, dc_gain: float = 1.0) -> TransferFunction:
        p = np.asarray(poles, complex)
        den = np.real(np.poly(p))
        return cls((dc_gain * den[-1],), tuple(den), tuple(p))


def _sections(roots) -> list[np.ndarray]:
    r = np.asarray(roots, complex)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(r)))) if r.size else 0.0
    pairs = sorted((x for x in r if x.imag > tol), key=abs)
    real = sorted((x.real for x in r if abs(x.imag) <= tol), key=abs)
    out = [np.array([c, np.conj(c)]) for c in pairs]
    out += [np.array(real[i : i + 2], complex) for i in range(0, len(real), 2)]
    return out


def _cascade(zeros, poles, gain: float):
    """Series connection of sections ``prod(s - z)/prod(s - p)``, each of unit DC gain when possible."""
    psec = _sections(poles)
    zleft = list(_sections(zeros))
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.array([[1.0]])
    k = float(np.real(gain))
    for sp in psec:
        sz = np.zeros(0, complex)
        for i, z in enumerate(zleft):
            if len(z) <= len(sp):
                sz = zleft.pop(i)
                break
        w = float(np.exp(np.mean(np.log(np.maximum(np.abs(sp), 1e-300)))))
        num = np.atleast_1d(np.real(np.poly(sz / w)))
        den = np.atleast_1d(np.real(np.poly(sp / w)))
        n0 = np.polyval(num, 0.0)
        g = den[-1] / n0 if abs(n0) > 1e-12 * np.max(np.abs(num)) else 1.0
        k *= w ** (len(sz) - len(sp)) / g
        a, b, c, d = _tf2ss(g * num, den)
        a, b = a * w, b * w  # realised in s/w, rescaled to s
        na = A.shape[0]
        A = np.block([[A, np.zeros((na, a.shape[0]))], [b @ C, a]])
        B = np.vstack([B, b @ D])
        C = np.hstack([d @ C, c])
        D = d @ D
    if zleft:
        raise ValueError("transfer function must be proper")
    return A, B, C * k, D * k


def _tf2ss(num, den):
    """Controllable canonical form of a proper SISO ``num/den`` (den monic after scaling)."""
    den = np.asarray(den, float) / den[0]
    n = len(den) - 1
    nu = np.zeros(n + 1)
    nu[n + 1 - len(num) :] = np.asarray(num, float) / 1.0
    d = nu[0]
    r = nu[1:] - d * den[1:]
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    return A, B, r.reshape(1, n), np.array([[d]])


def butterworth_poles(order: int, slowest_real_part: float) -> np.ndarray:
    """Butterworth poles of ``order`` scaled so the smallest |Re| equals ``slowest_real_part`` (rad/s)."""
    k = np.arange(1, order + 1)
    unit = np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))
    return unit * slowest_real_part / np.sin(np.pi / (2 * order))


def repeated_poles(order: int, slowest_real_part: float) -> np.ndarray:
    """``order`` real poles all at ``−slowest_real_part`` (rad/s): ``1/(s/a + 1)^order``."""
    return np.full(order, -float(slowest_real_part), complex)


POLE_PATTERNS = {"repeated": repeated_poles, "butterworth": butterworth_poles}


@dataclass(frozen=True)
class ParasiticDynamics:
    """Per-joint actuator (command → torque), position-sensor and velocity-sensor transfer functions."""

    actuator: tuple[TransferFunction, TransferFunction]
    position_sensor: tuple[TransferFunction, TransferFunction]
    velocity_sensor: tuple[TransferFunction, TransferFunction]
    note: str = ""

    def blocks(self) -> list[tuple[str, int, TransferFunction]]:
        return [
            *(("position_sensor", j, g) for j, g in enumerate(self.position_sensor)),
            *(("velocity_sensor", j, g) for j, g in enumerate(self.velocity_sensor)),
            *(("actuator", j, g) for j, g in enumerate(self.actuator)),
        ]

    @property
    def mu(self) -> float:
        """Section 4: inverse of the smallest |Re λ| over all blocks' eigenvalues, s."""
        return 1.0 / min(np.min(np.abs(g.poles.real)) for _, _, g in self.blocks())


def surrogate_parasitics(
    mu: float = MU_PAPER, orders=((1, 1), (3, 3), (7, 10)), pattern: str = DEFAULT_PATTERN
) -> ParasiticDynamics:
    """The documented surrogate (module docstring): unit-DC-gain all-pole blocks, slowest pole at −1/μ.

    ``orders`` = ((actuator 1, 2), (position sensor 1, 2), (velocity sensor 1, 2)), the paper's orders.
    ``pattern``: ``"repeated"`` (every pole at −1/μ, the most phase lag the paper's statement allows)
    or ``"butterworth"`` (maximally flat, each block's slowest pole at −1/μ).
    """
    if pattern not in POLE_PATTERNS:
        raise ValueError(f"unknown pole pattern {pattern!r}; known: {', '.join(POLE_PATTERNS)}")
    poles = POLE_PATTERNS[pattern]
    a, p, v = orders
    make = [tuple(TransferFunction.from_poles(poles(n, 1.0 / mu)) for n in pair) for pair in (a, p, v)]
    what = {"repeated": "every pole at -1/mu", "butterworth": "Butterworth, slowest pole at -1/mu"}
    note = f"surrogate '{pattern}': unit-DC-gain blocks, {what[pattern]}, mu={mu:g} s"
    return ParasiticDynamics(*make, note=note)


@dataclass(frozen=True)
class KangScara:
    """Rigid-body model in the form the robot simulator uses, plus the parasitic blocks.

    ``M(θ) ω' = τ − v(θ, ω) − b ω − f_c sign(ω)``; ``bias_torque`` is ``v + b ω`` (no gravity).
    """

    params: KangScaraParameters = field(default_factory=KangScaraParameters)
    parasitics: ParasiticDynamics = field(default_factory=surrogate_parasitics)

    n_joints: int = 2

    def with_payload(self, mass: float) -> KangScara:
        return replace(self, params=self.params.replace(payload_mass=float(mass)))

    @property
    def coulomb(self) -> np.ndarray:
        return np.array([self.params.coulomb1, self.params.coulomb2])

    @property
    def viscous(self) -> np.ndarray:
        return np.array([self.params.viscous1, self.params.viscous2])

    def _inertia_terms(self) -> tuple[float, float, float]:
        """``(I1 about base, I2 about elbow, s)``, s = first moment of link 2 about the elbow (kg·m)."""
        p = self.params
        mp = p.payload_mass
        if not 0.0 <= mp <= p.payload_mass_max * (1 + 1e-12):
            raise ValueError(f"payload_mass {mp} outside 0..{p.payload_mass_max} kg")
        Ip = p.I_payload * mp / p.payload_mass_max if p.payload_mass_max > 0 else 0.0
        I1 = p.J_rotor1 + p.I_link1 + p.m_link1 * p.lc1**2 + p.J_stator2 + p.m_motor2 * p.l1**2
        I2 = p.J_rotor2 + p.I_link2 + p.m_link2 * p.lc2**2 + Ip + mp * p.l2**2
        I1 += (p.m_link2 + mp) * p.l1**2
        s = p.m_link2 * p.lc2 + mp * p.l2
        return I1, I2, s

    def mass_matrix(self, q) -> np.ndarray:
        """``M(θ)``, kg·m²."""
        I1, I2, s = self._inertia_terms()
        c = s * self.params.l1 * np.cos(q[1])
        return np.array([[I1 + I2 + 2 * c, I2 + c], [I2 + c, I2]])

    def coriolis(self, q, qd) -> np.ndarray:
        """Coriolis and centripetal torque ``v(θ, ω)``, N·m."""
        _, _, s = self._inertia_terms()
        h = s * self.params.l1 * np.sin(q[1])
        return np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])

    def coriolis_jacobian(self, q, qd) -> np.ndarray:
        """``∂v/∂ω`` at (θ, ω), N·m·s/rad."""
        _, _, s = self._inertia_terms()
        h = s * self.params.l1 * np.sin(q[1])
        return h * np.array([[-2 * qd[1], -2 * qd[0] - 2 * qd[1]], [2 * qd[0], 0.0]])

    def bias_torque(self, q, qd) -> np.ndarray:
        """``v(θ, ω) + b ω`` (gravity is absent), N·m."""
        return self.coriolis(q, qd) + self.viscous * np.asarray(qd)

    def inverse_inertia(self, q) -> np.ndarray:
        """``B(θ) = M(θ)^-1``, 1/(kg·m²)."""
        return np.linalg.inv(self.mass_matrix(q))
