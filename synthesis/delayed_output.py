"""Delayed-output digital tracking control: discrete error integrators plus delayed output samples.

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints",
section III, eqs (2), (6)-(9). The controller is

    u(k) = -( K1 y(k) + K2 y(k-h) + ... + K_{d+1} y(k-d h) + sum_j K_{d+1+j} xi_j(k) )

with integrators xi_j(k+1) = xi_j(k) + T xi_{j+1}(k) and xi_m(k+1) = xi_m(k) + T (y(k) - r(k)),
so for m = 2, xi_1 = x5 and xi_2 = x6 of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DelayedOutputStructure:
    """Controller structure: sample time ``T`` (s), basic delay ``h`` (samples), ``n_delays``
    delayed output samples beyond the current one, and ``n_integrators`` error integrators."""

    T: float
    h: int = 2
    n_delays: int = 3
    n_integrators: int = 2

    @property
    def n_gains(self) -> int:
        return self.n_delays + 1 + self.n_integrators

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(f"K{i + 1}" for i in range(self.n_gains))

    @property
    def buffer_length(self) -> int:
        """Samples of past output the controller stores: y(k-1) ... y(k - n_delays h)."""
        return self.n_delays * self.h

    @property
    def delays(self) -> tuple[int, ...]:
        return tuple(i * self.h for i in range(self.n_delays + 1))


@dataclass(frozen=True)
class DelayedOutputController:
    """A digital controller of the structure above with fixed gains.

    Its state is ``[xi_1 .. xi_m, y(k-1) .. y(k-L)]``. Use :meth:`initial_state`, then per
    sample :meth:`step` (returns the command and the next state).
    """

    structure: DelayedOutputStructure
    gains: np.ndarray

    def __post_init__(self):
        g = np.asarray(self.gains, float).ravel()
        if g.size != self.structure.n_gains:
            raise ValueError(f"expected {self.structure.n_gains} gains, got {g.size}")
        object.__setattr__(self, "gains", g)
        # plain floats: step() runs once per sample in every simulation, numpy overhead dominates
        object.__setattr__(self, "_k", tuple(float(v) for v in g))

    @classmethod
    def from_dict(cls, structure: DelayedOutputStructure, gains: dict[str, float]):
        missing = [n for n in structure.gain_names if n not in gains]
        if missing:
            raise KeyError(f"missing gains: {', '.join(missing)}")
        return cls(structure, np.array([gains[n] for n in structure.gain_names]))

    @property
    def T(self) -> float:
        return self.structure.T

    def gains_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.structure.gain_names, self.gains, strict=True)}

    @property
    def output_gains(self) -> np.ndarray:
        return self.gains[: self.structure.n_delays + 1]

    @property
    def integrator_gains(self) -> np.ndarray:
        return self.gains[self.structure.n_delays + 1 :]

    def initial_state(self, y0: float = 0.0, xi0=None) -> np.ndarray:
        """State at k = 0 with the delay line holding ``y0`` (eq (9) holds the past at y(0))."""
        s = self.structure
        xi = np.zeros(s.n_integrators) if xi0 is None else np.asarray(xi0, float)
        return np.concatenate([xi, np.full(s.buffer_length, float(y0))])

    def command(self, state: np.ndarray, y: float) -> float:
        return self._command(list(state), float(y))

    def _command(self, st: list, y: float) -> float:
        s = self.structure
        m, nd, k = s.n_integrators, s.n_delays, self._k
        u = k[0] * y
        for i in range(1, nd + 1):
            u += k[i] * st[m + i * s.h - 1]
        for j in range(m):
            u += k[nd + 1 + j] * st[j]
        return -u

    def step(self, state: np.ndarray, y: float, r: float) -> tuple[float, np.ndarray]:
        """Command ``u(k)`` from the sample ``y(k)`` and reference ``r(k)``, and the next state."""
        st = state.tolist() if isinstance(state, np.ndarray) else list(state)
        y = float(y)
        u = self._command(st, y)
        s = self.structure
        m, T = s.n_integrators, s.T
        nxt = [st[j] + T * st[j + 1] for j in range(m - 1)]
        nxt.append(st[m - 1] + T * (y - r))
        if s.buffer_length:
            nxt.append(y)
            nxt.extend(st[m:-1])
        return u, np.array(nxt)

    def transfer(self, z: complex | np.ndarray) -> complex | np.ndarray:
        """``D(z)`` with ``u = -D(z) y`` when ``r = 0`` (integrators included)."""
        s = self.structure
        z = np.asarray(z, complex)
        D = sum(k * z ** (-d) for k, d in zip(self.output_gains, s.delays, strict=True))
        # chain of integrators: xi_m = T/(z-1) y, xi_{j} = T/(z-1) xi_{j+1}
        integ = T_over = s.T / (z - 1.0)
        for j in range(s.n_integrators - 1, -1, -1):
            D = D + self.integrator_gains[j] * integ
            integ = integ * T_over
        return D


@dataclass(frozen=True)
class AugmentedLoop:
    """Open-loop matrices of the sampled plant with integrators and the output delay line.

    State ``z = [x (n), xi (m), y(k-1) .. y(k-L)]``; ``z(k+1) = A0 z + Bu u + Br r``,
    ``u = -K S z`` and the weighted vector of eq (8) is ``x_hat = E z``.
    """

    A0: np.ndarray
    Bu: np.ndarray
    Br: np.ndarray
    S: np.ndarray
    E: np.ndarray
    C: np.ndarray
    structure: DelayedOutputStructure

    def closed_loop(self, K) -> np.ndarray:
        return self.A0 - np.outer(self.Bu, np.asarray(K, float) @ self.S)

    def spectral_radius(self, K) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop(K)))))

    def step_response(self, K, n_steps: int, amplitude: float = 1.0) -> np.ndarray:
        """Output ``y(kT)``, k = 0..n_steps-1, of the linear closed loop for a step of ``r``."""
        Acl = self.closed_loop(K)
        z = np.zeros(Acl.shape[0])
        C = self.C
        y = np.empty(n_steps)
        for k in range(n_steps):
            y[k] = C @ z
            z = Acl @ z + self.Br * amplitude
        return y


def augment(Phi: np.ndarray, Gamma: np.ndarray, C: np.ndarray, structure: DelayedOutputStructure):
    """Build the :class:`AugmentedLoop` of eq (6) extended by the delay line of eq (7)."""
    Phi = np.asarray(Phi, float)
    n = Phi.shape[0]
    Gamma = np.asarray(Gamma, float).reshape(n)
    C = np.asarray(C, float).reshape(n)
    m, L, T = structure.n_integrators, structure.buffer_length, structure.T
    N = n + m + L
    A0 = np.zeros((N, N))
    A0[:n, :n] = Phi
    for j in range(m - 1):
        A0[n + j, n + j] = 1.0
        A0[n + j, n + j + 1] = T
    A0[n + m - 1, n + m - 1] = 1.0
    A0[n + m - 1, :n] = T * C
    if L:
        A0[n + m, :n] = C
        for i in range(1, L):
            A0[n + m + i, n + m + i - 1] = 1.0
    Bu = np.zeros(N)
    Bu[:n] = Gamma
    Br = np.zeros(N)
    Br[n + m - 1] = -T
    S = np.zeros((structure.n_gains, N))
    S[0, :n] = C
    for i, d in enumerate(structure.delays[1:], start=1):
        S[i, n + m + d - 1] = 1.0
    for j in range(m):
        S[structure.n_delays + 1 + j, n + j] = 1.0
    E = np.zeros((n + m, N))
    E[:, : n + m] = np.eye(n + m)
    Cz = np.zeros(N)
    Cz[:n] = C
    return AugmentedLoop(A0, Bu, Br, S, E, Cz, structure)
