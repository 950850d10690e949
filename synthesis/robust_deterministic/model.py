"""The SCARA with its parasitic blocks in singular-perturbation form (3.2)-(3.4), and B_o, β of eq (4.28).

State ordering as the package docstring states (:mod:`servosynth.synthesis.robust_deterministic`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servosynth.plants.kang_scara import KangScara


@dataclass(frozen=True)
class InertiaBound:
    """Scalar nominal inverse inertia ``B_o`` and ``β = max ||B(θ)/B_o − I||`` over a grid (eq 4.28).

    ``lambda_max``/``lambda_min``: extreme eigenvalues of ``B(θ) = M(θ)^-1`` over the grid, 1/(kg·m²).
    """

    B_o: float
    beta: float
    lambda_max: float
    lambda_min: float
    theta2_grid: np.ndarray
    payload_grid: np.ndarray


def inertia_bound(robot: KangScara, theta2_grid=None, payload_grid=None) -> InertiaBound:
    """Eq (4.28) with one scalar ``B_o`` over the joint angle θ2 and the payload range.

    M depends on θ2 only through cos θ2, so θ2 ∈ [0, π] covers every configuration.
    """
    th = np.linspace(0.0, np.pi, 181) if theta2_grid is None else np.asarray(theta2_grid, float)
    mp = robot.params.payload_mass_max
    pl = np.linspace(0.0, mp, 28) if payload_grid is None else np.asarray(payload_grid, float)
    lo, hi = np.inf, -np.inf
    for m in pl:
        r = robot.with_payload(m)
        for t2 in th:
            lam = np.linalg.eigvalsh(r.inverse_inertia([0.0, t2]))
            lo, hi = min(lo, lam[0]), max(hi, lam[-1])
    B_o = 0.5 * (hi + lo)
    return InertiaBound(B_o, (hi - lo) / (hi + lo), hi, lo, th, pl)


# --------------------------------------------------------------------------------------------------
# Singular-perturbation form
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SingularPerturbationForm:
    """``ẋ = A11 x + A12 y + B1 u``, ``μ ẏ = F (A21 x + y + B2 u)``, ``z = S x + C y`` (eqs 3.2-3.4).

    ``B_inertia`` is the 2x2 inverse inertia the slow rows use (``B_o I`` nominally, ``B(θ)`` frozen).
    """

    A11: np.ndarray
    A12: np.ndarray
    B1: np.ndarray
    A21: np.ndarray
    F: np.ndarray
    B2: np.ndarray
    C: np.ndarray
    S: np.ndarray
    mu: float
    B_inertia: np.ndarray
    fast_labels: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return self.A11.shape[0]

    @property
    def p(self) -> int:
        return self.F.shape[0]

    @property
    def Abar(self) -> np.ndarray:
        return self.A11 - self.A12 @ self.A21

    @property
    def Bbar(self) -> np.ndarray:
        return self.B1 - self.A12 @ self.B2


def singular_perturbation_form(
    robot: KangScara, B_inertia, mu: float | None = None
) -> SingularPerturbationForm:
    """Assemble (3.2)-(3.4) for the two-link arm; ``B_inertia`` scalar (B_o) or 2x2 (frozen B(θ))."""
    Bq = np.asarray(B_inertia, float) * (np.eye(2) if np.ndim(B_inertia) == 0 else 1.0)
    par = robot.parasitics
    mu = par.mu if mu is None else float(mu)
    n, m = 4, 2
    blocks = par.blocks()
    ss = [g.normalized_state_space(mu) for _, _, g in blocks]
    p = sum(a.shape[0] for a, *_ in ss)
    A11 = np.zeros((n, n))
    A11[:2, 2:] = np.eye(2)
    A12, B1 = np.zeros((n, p)), np.zeros((n, m))
    A21, F, B2 = np.zeros((p, n)), np.zeros((p, p)), np.zeros((p, m))
    C, S = np.zeros((n, p)), np.zeros((n, n))
    labels = []
    o = 0
    for (kind, j, _), (Fn, bn, cn, dn) in zip(blocks, ss, strict=True):
        k = Fn.shape[0]
        r = slice(o, o + k)
        F[r, r] = Fn
        col = np.linalg.solve(Fn, bn).ravel()
        if kind == "actuator":
            B2[r, j] = col
            # ẋ_ω = ω̇_d − ω̇ = −B τ + ...; τ_j = cn y + dn u_j
            A12[2:, r] = -np.outer(Bq[:, j], cn.ravel())
            B1[2:, j] = -Bq[:, j] * dn.item()
        else:
            i = j if kind == "position_sensor" else 2 + j
            A21[r, i] = col
            C[i, r] = cn.ravel()
            S[i, i] += dn.item()
        labels += [f"{kind}{j + 1}[{s}]" for s in range(k)]
        o += k
    return SingularPerturbationForm(A11, A12, B1, A21, F, B2, C, S, mu, Bq, tuple(labels))


def frozen_forms(
    robot: KangScara, theta2_grid, payload_grid
) -> list[tuple[float, float, SingularPerturbationForm]]:
    out = []
    for m in payload_grid:
        r = robot.with_payload(m)
        for t2 in theta2_grid:
            out.append((float(t2), float(m), singular_perturbation_form(robot, r.inverse_inertia([0.0, t2]))))
    return out
