"""Linear time-invariant plants with Coulomb-friction and disturbance input columns, gear backlash in a
shaft spring, exact ZOH, and their states at rest."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class FrictionElement:
    """A Coulomb friction torque ``-level * sign(x[velocity_index])`` entering through ``column``.

    Parameters
    ----------
    name : str
        Label, e.g. ``"motor"`` or ``"load"``.
    level : float
        Friction torque magnitude, N·m.
    velocity_index : int
        State index of the velocity the friction opposes.
    column : ndarray, shape (n,)
        How one N·m of friction torque enters dx/dt.
    """

    name: str
    level: float
    velocity_index: int
    column: np.ndarray


@dataclass(frozen=True)
class GearBacklash:
    """A dead band of total width ``width`` in a shaft spring between two inertias (gear play).

    The linear plant's ``A`` holds the spring in contact, torque ``stiffness * delta`` with the
    deflection ``delta = deflection @ x`` (rad). With the play the spring torque is
    ``stiffness * (delta - clip(delta, -width/2, width/2))``: zero while ``|delta| <= width/2``
    (the teeth apart), the linear spring shifted by ``width/2`` in contact. The torque enters
    ``dx/dt`` through ``column`` (per N·m), so ``A`` contains ``stiffness * outer(column,
    deflection)``.

    Parameters
    ----------
    name : str
        Label, e.g. ``"joint"``.
    width : float
        Total play, rad of ``delta`` (0: no play, the linear spring).
    deflection : ndarray, shape (n,)
        Row giving the spring's deflection from the state, rad.
    column : ndarray, shape (n,)
        How one N·m of spring torque enters dx/dt.
    stiffness : float
        Spring stiffness in contact, N·m/rad.
    """

    name: str
    width: float
    deflection: np.ndarray
    column: np.ndarray
    stiffness: float

    def torque_column(self) -> np.ndarray:
        """``stiffness * column``: dx/dt per rad of deflection."""
        return self.stiffness * np.asarray(self.column, float)


@dataclass(frozen=True)
class LinearPlant:
    """Continuous LTI plant ``dx/dt = A x + B u + sum_i E_i f_i + E_d d``, ``y = C x``.

    ``u`` is the command (units of the plant's input, e.g. amplifier volts); ``d`` is a
    disturbance torque in N·m entering through ``E_disturbance``. ``gear_backlash`` lists dead
    bands in springs of ``A`` (:class:`GearBacklash`); linear analysis and design use ``A`` (the
    teeth in contact), the simulator the contact model.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    friction: tuple[FrictionElement, ...] = ()
    E_disturbance: np.ndarray | None = None
    state_names: tuple[str, ...] = ()
    name: str = "linear"
    meta: dict = field(default_factory=dict, compare=False)
    gear_backlash: tuple[GearBacklash, ...] = ()

    def __post_init__(self):
        A = np.atleast_2d(np.asarray(self.A, float))
        n = A.shape[0]
        B = np.asarray(self.B, float).reshape(n, -1)
        C = np.asarray(self.C, float).reshape(-1, n)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        if self.E_disturbance is not None:
            object.__setattr__(self, "E_disturbance", np.asarray(self.E_disturbance, float).reshape(n))
        if not self.state_names:
            object.__setattr__(self, "state_names", tuple(f"x{i + 1}" for i in range(n)))

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def without_friction(self) -> LinearPlant:
        return LinearPlant(
            self.A, self.B, self.C, (), self.E_disturbance, self.state_names, self.name, self.meta,
            self.gear_backlash,
        )  # fmt: skip

    def discretize(self, T: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation ``(Phi, Gamma)`` at sample time ``T`` (s)."""
        return zoh(self.A, self.B, T)

    @classmethod
    def from_statespace(
        cls, sys, *, friction=(), E_disturbance=None, name: str = "statespace"
    ) -> LinearPlant:
        """A plant from a continuous-time ``control.StateSpace`` (or anything with A, B, C, D, dt).

        ``D`` must be zero (a sampled plant output cannot respond to the command held over the same
        sample) and ``dt`` 0 (continuous time).
        """
        dt = getattr(sys, "dt", 0)
        if dt not in (0, None):
            raise ValueError(f"the plant must be continuous-time (dt = 0), got dt = {dt}")
        D = np.asarray(getattr(sys, "D", 0.0), float)
        if np.any(D != 0):
            raise ValueError("the plant must be strictly proper (D = 0)")
        return cls(
            np.asarray(sys.A, float),
            np.asarray(sys.B, float),
            np.asarray(sys.C, float),
            tuple(friction),
            E_disturbance,
            name=name,
        )

    def to_statespace(self):
        """The plant without its friction and disturbance inputs as a ``control.StateSpace``."""
        import control

        return control.ss(self.A, self.B, self.C, np.zeros((self.C.shape[0], self.B.shape[1])))


def as_plant(plant) -> LinearPlant:
    """A :class:`LinearPlant` as it is, or one made from a ``control.StateSpace`` (``from_statespace``)."""
    if isinstance(plant, LinearPlant):
        return plant
    if all(hasattr(plant, k) for k in ("A", "B", "C")):
        return LinearPlant.from_statespace(plant)
    raise TypeError(f"expected a LinearPlant or a control.StateSpace, got {type(plant).__name__}")


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH: ``Phi = e^{AT}``, ``Gamma = int_0^T e^{As} ds B`` from one block exponential.

    The block form is exact even when ``A`` is singular (the flexible joint has a pole at 0).
    """
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    B = np.asarray(B, float).reshape(n, -1)
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def rest_state(plant: LinearPlant, y: float, u: float | None = None, d: float = 0.0) -> np.ndarray:
    """A state at rest with output ``y`` under the load torque ``d`` (N·m, through ``E_disturbance``).

    With ``u`` None the holding command is free: ``A x + B u + E d = 0``, ``C x = y`` solved for ``x``
    and ``u`` (least-norm if not unique); for the flexible joint this is the relaxed spring,
    ``x3 = x1 / Kp``. The initial state of a design from rest, the linear equilibrium of ``A``.

    With the held command ``u`` given (a record's first command), the linear equilibrium is kept when
    friction can absorb what ``u`` differs from its holding command by (a few counts of fed-back noise)
    without moving the state: a friction element holds that torque where it enters. Otherwise the
    equations at rest with ``u``, ``A x + B u + E d + sum_i col_i f_i = 0`` and ``C x = y``, are solved
    for ``x`` and the friction torques ``f_i`` that hold it, with the least friction (relative to each
    level) and, among those, the least ``|x|``; with no friction to hold it the least-squares state is
    returned (a replay then starts moving, as the record did). Gear plays sit in contact on the side the
    spring torque pushes. A single-input plant.
    """
    if u is None:
        n = plant.n_states
        M = np.block([[plant.A, plant.B], [plant.C, np.zeros((1, plant.B.shape[1]))]])
        rhs = np.zeros(n + 1)
        rhs[n] = y
        if d and plant.E_disturbance is not None:
            rhs[:n] = -plant.E_disturbance * d
        return np.linalg.lstsq(M, rhs, rcond=None)[0][:n]
    A, B, C = plant.A, plant.B[:, 0], plant.C[0]
    n = A.shape[0]
    cols = [e.column for e in plant.friction]
    levels = [max(e.level, 1e-12) for e in plant.friction]
    m = len(cols)
    x = _linear_equilibrium(plant, y, u, d)
    if x is None:
        rhs = -B * u - (plant.E_disturbance * d if plant.E_disturbance is not None else 0.0)
        M = np.zeros((n + 1, n + m))
        M[:n, :n] = A
        for j, c in enumerate(cols):
            M[:n, n + j] = c
        M[n, :n] = C
        b = np.concatenate([rhs, [y]])
        scale = np.concatenate([np.full(n, 1e-6 * (1.0 + abs(y))), 1.0 / np.asarray(levels)])
        # hard equations weighted far above the preference for small friction and small states
        W = 1e8 / (np.abs(M).max(axis=1, keepdims=True) + 1e-300)
        lhs = np.vstack([W * M, np.diag(scale)])
        x = np.linalg.lstsq(lhs, np.concatenate([W[:, 0] * b, np.zeros(n + m)]), rcond=None)[0][:n]
    for g in plant.gear_backlash:
        x = _in_contact(plant, g, x)
    x[np.abs(x) < 1e-15] = 0.0
    return x


def _linear_equilibrium(plant: LinearPlant, y: float, u: float, d: float) -> np.ndarray | None:
    """``x`` of the linear equilibrium at ``y`` under ``d`` when the friction elements can hold the
    torque of the held command's difference ``u - u_eq`` at that state (each within its level),
    else None."""
    A, B, C = plant.A, plant.B[:, 0], plant.C[0]
    n = A.shape[0]
    E = plant.E_disturbance if plant.E_disturbance is not None else np.zeros(n)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n], M[n, :n] = A, B, C
    b = np.concatenate([-E * d, [y]])
    sol, *_ = np.linalg.lstsq(M, b, rcond=None)
    if np.abs(M @ sol - b).max() > 1e-9 * (np.abs(b).max() + np.abs(M).max() * np.abs(sol).max() + 1e-300):
        return None
    x, du = sol[:n], u - float(sol[n])
    if du == 0.0:
        return x
    if not plant.friction:
        return None
    # friction torques f with sum_i col_i f_i = -B du, the least relative to the levels
    F = np.array([e.column for e in plant.friction]).T
    lev = np.array([max(e.level, 1e-300) for e in plant.friction])
    f, *_ = np.linalg.lstsq(F * lev, -B * du, rcond=None)
    if np.abs(F @ (f * lev) + B * du).max() > 1e-9 * np.abs(B * du).max() or np.abs(f).max() > 1.0:
        return None
    return x


def _in_contact(plant: LinearPlant, g: GearBacklash, x: np.ndarray) -> np.ndarray:
    """The rest state ``x`` of the linear spring with the teeth of a gear play ``g`` in contact on the
    side the spring torque pushes (the same torque, the deflection moved by ``width/2``); with no
    spring torque the teeth sit centred in the play."""
    delta = float(np.asarray(g.deflection) @ x)
    if not g.width > 0 or abs(g.stiffness * delta) <= 1e-12 * g.stiffness * g.width:
        return x
    A_gap = plant.A - np.outer(g.torque_column(), g.deflection)
    v = np.linalg.svd(np.vstack([A_gap, plant.C]))[2][-1]  # moves the deflection, no force, not y
    return x + np.sign(delta) * 0.5 * g.width * v / float(np.asarray(g.deflection) @ v)
