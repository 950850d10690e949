"""Nikolić & Milivojević's RzRyRy industrial robot with DC-motor joints: coupled dynamics from link data.

I. Ž. Nikolić, I. Milivojević, "Application of Pseudo-Derivative Feedback in Industrial Robots
Controllers", Facta Universitatis 2(8), 1998, section 2 and Table 1.

The paper's eqs (7)-(10) contain slips, so the dynamics are derived here from the link data
(Lagrange's equations, symbolically with CasADi) rather than transcribed. Frame conventions that
match the structure of the paper's eqs (8)-(9):

- joint 1 turns about the vertical; θ2 is measured from the upward vertical, θ3 relative to
  segment 2 (both about the horizontal axis η); θ4 (gripper, optional) turns about segment 3's axis;
- each segment's ζ axis is its longitudinal axis, η the joint axis, ξ the third axis;
- gravity enters as ``-(m2 a2 + (m3 + m_t) l2) g sin θ2 - ...`` (the upright pose is an unstable
  equilibrium), the load m_t is a point mass at the end of segment 3 (or at the gripper tip).

Input convention of :class:`NikolicRobot`: joint-side torque command ``τ = N K_i u / R`` (N·m), i.e.
the stall torque of the motor voltage ``u`` reflected through the gear. The back-emf damping
``N² K_i K_b / R`` and the motor viscous friction ``N² B_m`` are in :meth:`NikolicRobot.bias_torque`,
the rotor inertia ``N² J_a`` in :meth:`NikolicRobot.mass_matrix`. The motor's electromagnetic torque
is ``τ/N - b N q̇`` with ``b = K_i K_b / R``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class DCMotor:
    """Permanent-magnet DC motor, Table 1 (SI units)."""

    name: str
    J_a: float  # kg·m², rotor inertia
    B_m: float  # N·m·s/rad, rotor viscous friction
    K_i: float  # N·m/A, torque constant
    K_b: float  # V·s/rad, back-emf constant
    L: float  # H, winding inductance (neglected in eq (2))
    R: float  # ohm, winding resistance
    M_max: float  # N·m, largest motor torque without saturation

    @property
    def b(self) -> float:
        """Back-emf damping ``K_i K_b / R`` on the motor shaft, N·m·s/rad."""
        return self.K_i * self.K_b / self.R

    @property
    def u_max(self) -> float:
        """Motor voltage whose stall torque is ``M_max``, V."""
        return self.M_max * self.R / self.K_i


U9M4T = DCMotor("U9M4T", 56.484e-6, 80.913e-6, 0.043, 0.04297, 100e-6, 1.025, 1.4)
U12M4T = DCMotor("U12M4T", 233e-6, 303.39e-6, 0.10167, 0.10123, 100e-6, 0.91, 2.8)


@dataclass(frozen=True)
class RzRyRyParameters:
    """Link data of section 2 (three segments) and of section 4.2 (gripper segment 4).

    Inertias ``J_xi, J_eta, J_zeta`` are about each segment's centre of mass (kg·m²).
    """

    l1: float = 0.75
    l2: float = 0.5
    l3: float = 0.5
    a1: float = 0.4
    a2: float = 0.2
    a3: float = 0.2
    m1: float = 2.27
    m2: float = 15.91
    m3: float = 6.82
    J1: tuple[float, float, float] = (0.0194, 0.0388, 0.0267)
    J2: tuple[float, float, float] = (0.01, 3.7691, 3.6959)
    J3: tuple[float, float, float] = (0.0904, 0.2245, 0.2842)
    m_t: float = 2.5  # kg, load at the end of segment 3 (at the gripper tip with the gripper)
    N: float = 40.0  # gear ratio of every joint
    B_l: float = 0.2  # N·m·s/rad, bearing friction of every joint (load side)
    g: float = 9.81  # m/s²
    gripper: bool = False  # add the fourth (gripper) segment
    l4: float = 0.05
    a4: float = 0.025
    m4: float = 1.0
    J4: tuple[float, float, float] = (0.0034, 0.0034, 0.0005)
    motors: tuple[str, ...] = ("U9M4T", "U12M4T", "U9M4T", "U9M4T")

    def replace(self, **changes) -> RzRyRyParameters:
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def n_joints(self) -> int:
        return 4 if self.gripper else 3


MOTORS = {"U9M4T": U9M4T, "U12M4T": U12M4T}


def _rz(c, s):
    import casadi as ca

    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def _ry(c, s):
    import casadi as ca

    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


@lru_cache(maxsize=16)
def _dynamics_functions(p: RzRyRyParameters):
    """CasADi functions H(q), h(q, qd) = C(q, qd) qd + G(q), G(q) of the links (no rotors, no friction)."""
    import casadi as ca

    n = p.n_joints
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    z = ca.DM([0, 0, 1])
    R1 = _rz(ca.cos(q[0]), ca.sin(q[0]))
    R2 = R1 @ _ry(ca.cos(q[1]), ca.sin(q[1]))
    R3 = R1 @ _ry(ca.cos(q[1] + q[2]), ca.sin(q[1] + q[2]))
    e2, e3 = R2 @ z, R3 @ z
    p2 = ca.DM([0, 0, p.l1])
    p3 = p2 + p.l2 * e2
    bodies = [  # (mass, com position, rotation, body inertia diag, angular velocity)
        (p.m1, ca.DM([0, 0, p.a1]), R1, p.J1, qd[0] * z),
        (p.m2, p2 + p.a2 * e2, R2, p.J2, qd[0] * z + qd[1] * (R1 @ ca.DM([0, 1, 0]))),
        (p.m3, p3 + p.a3 * e3, R3, p.J3, qd[0] * z + (qd[1] + qd[2]) * (R1 @ ca.DM([0, 1, 0]))),
    ]
    load_at = p3 + p.l3 * e3
    if p.gripper:
        R4 = R3 @ _rz(ca.cos(q[3]), ca.sin(q[3]))
        bodies.append((p.m4, p3 + (p.l3 + p.a4) * e3, R4, p.J4, bodies[2][4] + qd[3] * e3))
        load_at = p3 + (p.l3 + p.l4) * e3
    T = 0
    V = 0
    for m, c, R, Jd, w in bodies:
        v = ca.jtimes(c, q, qd)
        wb = R.T @ w
        T += 0.5 * m * ca.dot(v, v) + 0.5 * (Jd[0] * wb[0] ** 2 + Jd[1] * wb[1] ** 2 + Jd[2] * wb[2] ** 2)
        V += m * p.g * c[2]
    vt = ca.jtimes(load_at, q, qd)
    T += 0.5 * p.m_t * ca.dot(vt, vt)
    V += p.m_t * p.g * load_at[2]
    H, _ = ca.hessian(T, qd)
    H = ca.simplify(H)
    G = ca.gradient(V, q)
    h = ca.jtimes(H @ qd, q, qd) - ca.gradient(T, q) + G
    return (
        _Fast(ca.Function("H", [q], [ca.densify(H)])),
        _Fast(ca.Function("h", [q, qd], [h])),
        _Fast(ca.Function("G", [q], [G])),
    )


class _Fast:
    """A CasADi function evaluated through preallocated buffers (≈10x less call overhead)."""

    def __init__(self, f):
        self._buf, self._eval = f.buffer()
        self._args = [np.zeros(f.size_in(i)[0] * f.size_in(i)[1]) for i in range(f.n_in())]
        self._shape = f.size_out(0)
        self._res = np.zeros(self._shape[0] * self._shape[1])
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._res))

    def __call__(self, *args):
        for a, v in zip(self._args, args, strict=True):
            a[:] = v
        self._eval()
        return self._res.reshape(self._shape, order="F").copy()


@dataclass(frozen=True)
class JointModel:
    """One joint as the single-axis servo of eq (2), quantities on the motor side.

    ``J_ef = J_a + H_ii/N²`` over the poses given; ``B_ef = B_m + B_l/N²``; ``b = K_i K_b / R``.
    """

    name: str
    motor: DCMotor
    N: float
    J_ef_min: float  # kg·m²
    J_ef_max: float  # kg·m²
    B_ef: float  # N·m·s/rad
    H_ii_range: tuple[float, float]  # kg·m², link-side inertia seen by the joint

    @property
    def b(self) -> float:
        return self.motor.b

    @property
    def gain(self) -> float:
        """``K_i/(N R)``: from controller volts to the normalised torque of eqs (13)-(14)."""
        return self.motor.K_i / (self.N * self.motor.R)


@dataclass(frozen=True)
class NikolicRobot:
    """Coupled RzRyRy robot driven by DC motors through gears (protocol of verification.robot)."""

    params: RzRyRyParameters = field(default_factory=RzRyRyParameters)

    @property
    def n_joints(self) -> int:
        return self.params.n_joints

    @property
    def motors(self) -> tuple[DCMotor, ...]:
        return tuple(MOTORS[m] for m in self.params.motors[: self.n_joints])

    @property
    def coulomb(self) -> np.ndarray:
        """The paper has no Coulomb friction."""
        return np.zeros(self.n_joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"joint{i + 1}" for i in range(self.n_joints))

    def link_inertia(self, q) -> np.ndarray:
        """``H(θ)`` of eq (4) on the joint side, links and load only, kg·m²."""
        return _dynamics_functions(self.params)[0](q)

    def gravity(self, q) -> np.ndarray:
        """``G(θ)`` of eq (4), N·m (joint side)."""
        return _dynamics_functions(self.params)[2](q).ravel()

    def rotor_inertia(self) -> np.ndarray:
        return np.array([self.params.N**2 * m.J_a for m in self.motors])

    def viscous(self) -> np.ndarray:
        """Joint-side viscous coefficient ``B_l + N² (B_m + K_i K_b/R)``, N·m·s/rad."""
        N = self.params.N
        return np.array([self.params.B_l + N**2 * (m.B_m + m.b) for m in self.motors])

    def mass_matrix(self, q) -> np.ndarray:
        return self.link_inertia(q) + np.diag(self.rotor_inertia())

    def bias_torque(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal + gravity + viscous (bearing, rotor, back-emf) torques, N·m."""
        qd = np.asarray(qd, float)
        h = _dynamics_functions(self.params)[1](q, qd).ravel()
        return h + self.viscous() * qd

    def torque_limit(self) -> np.ndarray:
        """Joint-side command limit ``N M_max`` (motor saturation), N·m."""
        return np.array([self.params.N * m.M_max for m in self.motors])

    def motor_torque(self, tau_cmd, qd) -> np.ndarray:
        """Electromagnetic motor torque ``K_i i = τ/N - b N q̇`` for the joint-side command τ, N·m."""
        N = self.params.N
        b = np.array([m.b for m in self.motors])
        return np.asarray(tau_cmd, float) / N - b * N * np.asarray(qd, float)

    def joint_model(self, i: int, poses) -> JointModel:
        """Joint ``i`` (0-based) as in eq (2), with ``J_ef`` over ``poses`` (array of shape (k, n))."""
        poses = np.atleast_2d(np.asarray(poses, float))
        Hii = np.array([self.link_inertia(pose)[i, i] for pose in poses])
        m, N = self.motors[i], self.params.N
        return JointModel(
            name=self.joint_names[i],
            motor=m,
            N=N,
            J_ef_min=m.J_a + Hii.min() / N**2,
            J_ef_max=m.J_a + Hii.max() / N**2,
            B_ef=m.B_m + self.params.B_l / N**2,
            H_ii_range=(float(Hii.min()), float(Hii.max())),
        )

    def workspace_grid(self, q_min, q_max, n: int = 61) -> np.ndarray:
        """Poses on a grid of the joint box (joint 1 and 4 do not change any inertia; kept at q_min)."""
        q_min, q_max = np.asarray(q_min, float), np.asarray(q_max, float)
        g2 = np.linspace(q_min[1], q_max[1], n)
        g3 = np.linspace(q_min[2], q_max[2], n)
        G2, G3 = np.meshgrid(g2, g3)
        poses = np.tile(q_min, (G2.size, 1))
        poses[:, 1], poses[:, 2] = G2.ravel(), G3.ravel()
        return poses


def nikolic_robot(params: RzRyRyParameters | None = None, **overrides) -> NikolicRobot:
    """The robot of the paper (three segments; ``gripper=True`` adds segment 4)."""
    return NikolicRobot((params or RzRyRyParameters()).replace(**overrides))
