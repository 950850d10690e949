"""The closed loop of one robot: right-hand side, recorded signals and the hybrid stick/slip friction modes.

Coulomb friction is an exact hybrid model, not a smoothing: every joint is either *sliding* (friction
``level * sign`` with the sign fixed for the mode, so the right-hand side is smooth) or *stuck*
(``qd_j = qdd_j = 0`` exactly, friction torque equal to whatever holds it). Mode switches are terminal
events (:class:`ModeEvent`) after which the integration restarts in the new mode:

* a sliding joint whose velocity crosses zero is checked for sticking;
* a stuck joint breaks away when the holding torque, computed from the constrained dynamics
  ``M qdd = tau - bias - f`` with ``qdd_j = 0`` for the stuck joints and the others free, exceeds
  its level.

When several joints are at zero velocity the new mode is found by enumerating stuck / sliding(+) /
sliding(-) for each of them and taking the first consistent assignment (stuck joints within their
level, sliding joints accelerating in their sliding direction), preferring the assignment closest to
the event that triggered it (:meth:`ClosedLoop.decide_mode`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from servosynth.verification.robot.realisation import BlockBank

__all__ = [
    "SLIDE_NEG",
    "SLIDE_POS",
    "STUCK",
    "ClosedLoop",
    "ModeEvent",
    "coulomb_levels",
    "velocity_mode",
]

#: Friction mode of a joint: stuck, or sliding in the positive or negative direction.
STUCK, SLIDE_POS, SLIDE_NEG = 0, 1, -1


def coulomb_levels(robot, n: int, friction: bool) -> np.ndarray:
    """The robot's Coulomb level per joint (N·m), or zeros with ``friction=False``."""
    c = np.broadcast_to(np.asarray(getattr(robot, "coulomb", 0.0), float), (n,)).copy()
    if np.any(c < 0):
        raise ValueError("Coulomb levels must be >= 0")
    return c if friction else np.zeros(n)


def velocity_mode(qd: np.ndarray) -> np.ndarray:
    """Sliding direction of every joint from its velocity (zero counts as positive)."""
    return np.where(qd < 0, SLIDE_NEG, SLIDE_POS).astype(int)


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


@dataclass(frozen=True)
class ModeEvent:
    """A terminal event of the current friction mode; the integration stops where ``self(t, y)`` crosses
    zero in ``direction``.

    ``kind="zero_velocity"``: joint ``joint`` sliding in direction ``sign`` comes to rest (falls to
    zero). ``kind="breakaway"``: stuck joint ``joint`` held by more than its level in direction
    ``sign`` (rises to zero).
    """

    loop: ClosedLoop
    kind: str
    joint: int
    sign: int

    @property
    def direction(self) -> int:
        """Crossing direction that fires the event: +1 rising, -1 falling."""
        return 1 if self.kind == "breakaway" else -1

    def __call__(self, t: float, y: np.ndarray) -> float:
        lp, j, s = self.loop, self.joint, self.sign
        if self.kind == "breakaway":
            _, f, _ = lp.holding(t, y, lp.mode)
            return s * f[j] - lp.levels[j]
        return s * y[lp.n + j]


class ClosedLoop:
    """Right-hand side, signals and friction-mode logic of one closed loop (mutable: the mode, the held
    command and the robot change at events and restarts).

    The state is ``y = [q, qd, actuator states, position-sensor states, velocity-sensor states,
    continuous controller states]``; the slices ``sa``, ``sp``, ``sv``, ``sc`` pick the blocks.

    Parameters
    ----------
    robot : object
        Plant protocol of :func:`~servosynth.verification.robot.simulate_robot`.
    controller : object
        Continuous or sampled (has ``T``) controller.
    reference : Reference
        Desired joint motion (:mod:`servosynth.verification.references`).
    act, psen, vsen : BlockBank
        Actuator, position-sensor and velocity-sensor blocks.
    torque_limit : float or (n,) array or None
        ``|tau|`` saturation, N·m.
    disturbance : callable or None
        ``t -> (n,)`` torque added to the joint torque, N·m.
    levels : (n,) array
        Coulomb level per joint, N·m.
    """

    def __init__(
        self,
        robot,
        controller,
        reference,
        act: BlockBank,
        psen: BlockBank,
        vsen: BlockBank,
        torque_limit,
        disturbance,
        levels: np.ndarray,
    ):
        self.robot = robot
        self.ctrl = controller
        self.ref = reference
        self.n = n = int(robot.n_joints)
        self._ref_has_shape = tuple(getattr(reference, "shape", ())) == (n,)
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

    def desired(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, qd_d, qdd_d)`` at ``t``, each of shape ``(n,)`` (a scalar reference on one joint too)."""
        if self._ref_has_shape:
            return self.ref.derivatives(t)
        n = self.n
        r, rd, rdd = self.ref.derivatives(t)
        return np.reshape(r, n), np.reshape(rd, n), np.reshape(rdd, n)

    def ref_at(self, t: float):
        """:meth:`desired` within the current piece: a piece ending at a reference breakpoint sees the
        left limit there (a step applies after)."""
        return self.desired(min(t, self.t_cap))

    def set_robot(self, robot, levels: np.ndarray) -> None:
        """Switch to ``robot`` (same joints, e.g. a payload picked up) with its Coulomb ``levels``."""
        self.robot, self.levels, self.has_friction = robot, levels, levels > 0
        self.mode = self._mode

    @property
    def mode(self) -> np.ndarray:
        """Friction mode per joint: :data:`STUCK`, :data:`SLIDE_POS` or :data:`SLIDE_NEG`."""
        return self._mode

    @mode.setter
    def mode(self, value):
        # mode changes only at events: precompute what the right-hand side needs
        self._mode = np.asarray(value, int).copy()
        self._masks = self._friction_pattern(self._mode)

    @property
    def stuck(self) -> np.ndarray:
        """Joints stuck in the current mode (bool, ``(n,)``)."""
        return self._masks[0]

    @property
    def sliding_friction(self) -> np.ndarray:
        """Friction torque of the sliding joints in the current mode (0 on stuck joints), N·m."""
        return self._masks[1]

    def _friction_pattern(self, mode):
        stuck = (mode == STUCK) & self.has_friction
        f_slide = np.where(stuck, 0.0, self.levels * mode)
        free = ~stuck
        return stuck, f_slide, free, bool(stuck.any()), np.ix_(free, free), np.ix_(stuck, free)

    # -- signals ---------------------------------------------------------------------------------
    def measure(self, y):
        """Sensor outputs ``(q_meas, qd_meas)`` of the state ``y``."""
        n = self.n
        q, qd = y[:n], y[n : 2 * n]
        qm = self.psen.C @ y[self.sp] + self.psen.D * q if self.psen.n_states else self.psen.D * q
        qdm = self.vsen.C @ y[self.sv] + self.vsen.D * qd if self.vsen.n_states else self.vsen.D * qd
        return qm, qdm

    def command(self, t, y, qm, qdm, ref):
        """Controller command: the held sample, or the continuous law's output."""
        if self.sampled:
            return self.u_hold
        return np.asarray(self.ctrl.output(t, y[self.sc], qm, qdm, ref), float).reshape(self.n)

    def torque(self, t, y, u):
        """Joint torque from the command ``u``: actuator, saturation, disturbance (N·m)."""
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
        """``dy/dt`` in the current mode."""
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
        """The recorded signals ``(u, tau, q_meas, qd_meas, q_d, qd_d, friction, stuck)`` at ``(t, y)``."""
        n = self.n
        qm, qdm = self.measure(y)
        ref = self.ref_at(t)
        u = self.command(t, y, qm, qdm, None if self.sampled else ref)
        tau = self.torque(t, y, u)
        _, f, stuck = self.accel(y[:n], y[n : 2 * n], tau)
        return u.copy(), tau, qm, qdm, ref[0], ref[1], f, stuck

    def holding(self, t, y, mode):
        """:meth:`accel` for ``mode`` at ``(t, y)``: accelerations, friction (holding) torques, stuck."""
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
                opts.append((s, -s, STUCK))
            else:
                opts.append((STUCK, SLIDE_POS, SLIDE_NEG))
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
                if mode[j] == STUCK:
                    ok &= abs(f[j]) <= self.levels[j] * (1.0 + 1e-12)
                else:
                    ok &= mode[j] * qdd[j] >= (-a_tol[j] if j in breaking else 0.0)
            if ok:
                return mode
        return None

    def events(self) -> list[ModeEvent]:
        """Terminal events of the current mode: breakaway (both directions) of every stuck joint, zero
        velocity of every sliding joint with friction."""
        evs = []
        for j in range(self.n):
            if not self.has_friction[j]:
                continue
            if self.mode[j] == STUCK:
                evs += [ModeEvent(self, "breakaway", j, s) for s in (1, -1)]
            else:
                evs.append(ModeEvent(self, "zero_velocity", j, int(self.mode[j])))
        return evs
