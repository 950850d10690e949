"""The linear closed loop of the design: Riccati eq (3.7), F̃(γ), its blocks, and the sampled loop's radius."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_are

from servosynth.plants.linear import zoh
from servosynth.synthesis.robust_deterministic.model import SingularPerturbationForm


def riccati(Abar, Bbar, Q, gamma0: float) -> np.ndarray:
    """Eq (3.7): ``K Ā + Āᵀ K + Q − 2 γ0 K B̄ B̄ᵀ K = 0`` (a CARE with R = I/(2 γ0))."""
    m = Bbar.shape[1]
    return solve_continuous_are(Abar, Bbar, Q, np.eye(m) / (2.0 * gamma0))


def F_tilde(spf: SingularPerturbationForm, Kbar: np.ndarray, gamma: float) -> np.ndarray:
    """``F̃(γ) = F [I − γ B2 B̄ᵀ K C]``."""
    return spf.F @ (np.eye(spf.p) - gamma * spf.B2 @ Kbar @ spf.C)


def closed_loop_blocks(spf: SingularPerturbationForm, Kbar, gain: float):
    """Linear loop ``u = −gain K̄ z``: ``ẋ = Axx x + Axy y``, ``μ ẏ = D x + G y``."""
    Gk = gain * Kbar
    Axx = spf.A11 - spf.B1 @ Gk @ spf.S
    Axy = spf.A12 - spf.B1 @ Gk @ spf.C
    D = spf.F @ (spf.A21 - spf.B2 @ Gk @ spf.S)
    G = spf.F @ (np.eye(spf.p) - spf.B2 @ Gk @ spf.C)
    return Axx, Axy, D, G


def full_loop(spf, Kbar, gain):
    """``(As, Af)`` with the linear closed loop ``A(μ) = As + Af/μ``."""
    Axx, Axy, D, G = closed_loop_blocks(spf, Kbar, gain)
    n, p = spf.n, spf.p
    As = np.block([[Axx, Axy], [np.zeros((p, n)), np.zeros((p, p))]])
    Af = np.block([[np.zeros((n, n)), np.zeros((n, p))], [D, G]])
    return As, Af


def sampled_spectral_radius(spf: SingularPerturbationForm, Kbar, gain: float, T: float, delay: float = 0.0):
    """Spectral radius of the linear loop sampled at T with ZOH, the sample applied ``delay`` s later.

    Plant ``Ẋ = Ac X + Bc u`` (slow + parasitic states, frozen inertia); state ``[X_k, u_{k−1}]``.
    """
    n, p = spf.n, spf.p
    Ac = np.block([[spf.A11, spf.A12], [spf.F @ spf.A21 / spf.mu, spf.F / spf.mu]])
    Bc = np.vstack([spf.B1, spf.F @ spf.B2 / spf.mu])
    Cz = np.hstack([spf.S, spf.C])
    Gk = gain * Kbar @ Cz
    N, m = n + p, Bc.shape[1]
    Phi, _ = zoh(Ac, Bc, T)
    Phi1, G1 = zoh(Ac, Bc, T - delay)
    if delay > 0:
        _, Gd = zoh(Ac, Bc, delay)
        Ga = Phi1 @ Gd
    else:
        Ga = np.zeros((N, m))
    Acl = np.block([[Phi - G1 @ Gk, Ga], [-Gk, np.zeros((m, m))]])
    return float(np.max(np.abs(np.linalg.eigvals(Acl))))
