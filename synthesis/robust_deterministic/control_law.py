"""The control law (3.8)-(3.11) with its prefilters, as a continuous and as a sampled (ZOH) controller."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from servosynth.plants.kang_scara import KangScara
from servosynth.plants.linear import zoh


def _prefilter(robot: KangScara):
    """Block-diagonal realisation of G_θd = G_θ and G_ωd = G_ω (input [θd; ωd], output [θ̂d; ω̂d])."""
    par = robot.parasitics
    ss = [g.state_space() for g in (*par.position_sensor, *par.velocity_sensor)]
    N = sum(a.shape[0] for a, *_ in ss)
    A, B, C, D = np.zeros((N, N)), np.zeros((N, 4)), np.zeros((4, N)), np.zeros((4, 4))
    o = 0
    for i, (a, b, c, d) in enumerate(ss):
        k = a.shape[0]
        A[o : o + k, o : o + k], B[o : o + k, i], C[i, o : o + k], D[i, i] = a, b.ravel(), c.ravel(), d.item()
        o += k
    return A, B, C, D


@dataclass(frozen=True)
class ControlLaw:
    """Eqs (3.8)-(3.11): ``u = −γ1 K̄ z − ρ K̄ z / (||K̄ z|| + ε)``, K̄ = B̄ᵀK (u in N·m)."""

    Kbar: np.ndarray
    gamma1: float
    epsilon: float
    rho: float

    def __call__(self, z: np.ndarray) -> np.ndarray:
        w = self.Kbar @ z
        return -self.gamma1 * w - self.rho * w / (np.linalg.norm(w) + self.epsilon)


@dataclass(frozen=True)
class RobustDeterministicController:
    """Continuous controller for ``simulate_robot``: prefilters (states) + the static law on z."""

    law: ControlLaw
    prefilter: tuple = field(repr=False)
    ref0: tuple = ((0.0, 0.0), (0.0, 0.0))

    @property
    def n_states(self) -> int:
        return self.prefilter[0].shape[0]

    def initial_state(self) -> np.ndarray:
        A, B, _, _ = self.prefilter
        r = np.concatenate([np.asarray(v, float) for v in self.ref0])
        return np.linalg.solve(A, -B @ r) if A.size else np.zeros(0)

    def _z(self, xc, q_meas, qd_meas, ref):
        _, _, C, D = self.prefilter
        r = np.concatenate([np.asarray(ref[0], float), np.asarray(ref[1], float)])
        zhat = C @ xc + D @ r
        return zhat - np.concatenate([q_meas, qd_meas])

    def derivative(self, t, xc, q_meas, qd_meas, ref):
        A, B, _, _ = self.prefilter
        return A @ xc + B @ np.concatenate([np.asarray(ref[0], float), np.asarray(ref[1], float)])

    def output(self, t, xc, q_meas, qd_meas, ref):
        return self.law(self._z(xc, q_meas, qd_meas, ref))


@dataclass(frozen=True)
class SampledRobustDeterministicController:
    """The same law sampled every ``T`` s, prefilters discretised by exact ZOH (``simulate_robot``)."""

    law: ControlLaw
    T: float
    Phi: np.ndarray = field(repr=False)
    Gamma: np.ndarray = field(repr=False)
    Cp: np.ndarray = field(repr=False)
    Dp: np.ndarray = field(repr=False)
    x0: np.ndarray = field(repr=False)

    def initial_state(self) -> np.ndarray:
        return self.x0.copy()

    def step(self, state, q_meas, qd_meas, ref_k):
        r = np.concatenate([np.asarray(ref_k[0], float), np.asarray(ref_k[1], float)])
        z = self.Cp @ state + self.Dp @ r - np.concatenate([q_meas, qd_meas])
        return self.law(z), self.Phi @ state + self.Gamma @ r


def continuous_controller(robot: KangScara, law: ControlLaw, ref0=((0.0, 0.0), (0.0, 0.0))):
    return RobustDeterministicController(law, _prefilter(robot), ref0)


def sampled_controller(robot: KangScara, law: ControlLaw, T: float, ref0=((0.0, 0.0), (0.0, 0.0))):
    A, B, C, D = _prefilter(robot)
    Phi, Gam = zoh(A, B, T)
    r = np.concatenate([np.asarray(v, float) for v in ref0])
    return SampledRobustDeterministicController(law, T, Phi, Gam, C, D, np.linalg.solve(A, -B @ r))
