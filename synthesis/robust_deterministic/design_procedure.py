"""Kang's section 3 design for one parameter set: the gains, every assumption checked, Γ sets, ρ bounds."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from servosynth.plants.kang_scara import KangScara
from servosynth.synthesis.robust_deterministic.bounds import rho_bound_lmi, rho_bound_lyapunov
from servosynth.synthesis.robust_deterministic.control_law import ControlLaw
from servosynth.synthesis.robust_deterministic.loop import F_tilde, riccati
from servosynth.synthesis.robust_deterministic.model import (
    InertiaBound,
    SingularPerturbationForm,
    inertia_bound,
    singular_perturbation_form,
)
from servosynth.synthesis.robust_deterministic.stable_intervals import intersect, stable_intervals


@dataclass(frozen=True)
class AssumptionCheck:
    """``holds``; ``margin`` > 0 for an inequality with room (rhs − lhs), −|residual| for an identity."""

    holds: bool
    margin: float
    detail: str = ""


@dataclass(frozen=True)
class RobustDeterministicDesign:
    """Everything section 3 defines for one parameter set (orderings: the package docstring)."""

    Q: np.ndarray
    gamma0: float
    gamma1: float
    epsilon: float
    rho: float
    inertia: InertiaBound
    spf: SingularPerturbationForm
    K: np.ndarray
    Kbar: np.ndarray
    riccati_residual: float
    alphas: dict
    assumptions: dict
    Gamma_1: tuple[float, float]
    Gamma_2: tuple[tuple[float, float], ...]
    Gamma_star: tuple[tuple[float, float], ...]
    rho_bound_lyapunov: float
    rho_bound_lmi: float
    rho_lmi_info: dict
    timings: dict

    @property
    def law(self) -> ControlLaw:
        return ControlLaw(self.Kbar, self.gamma1, self.epsilon, self.rho)

    @property
    def linearised_gain(self) -> float:
        """Gain of the law's linearisation at z = 0: γ1 + ρ/ε (p_n ≈ −(ρ/ε) K̄ z there)."""
        return self.gamma1 + self.rho / self.epsilon

    def plot(self):
        """F̃(γ) spectrum abscissa over γ with Γ1, Γ2 shaded; returns the Figure."""
        import matplotlib.pyplot as plt

        g = np.linspace(0.0, max(3 * self.Gamma_1[0], 1.0), 200)
        a = [np.max(np.linalg.eigvals(F_tilde(self.spf, self.Kbar, x)).real) for x in g]
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(g, a, label="max Re λ(F̃(γ))")
        ax.axvspan(self.Gamma_1[0], g[-1], alpha=0.15, color="C1", label="Γ1")
        ax.axvline(self.gamma1, color="k", lw=0.8, label="γ1")
        ax.set_xlabel("γ")
        ax.set_ylabel("max Re λ (normalised by μ)")
        ax.legend()
        ax.grid(True, alpha=0.3)
        return fig


def _check(ok, margin, detail):
    return AssumptionCheck(bool(ok), float(margin), detail)


def design(
    robot: KangScara,
    Q,
    gamma0: float,
    gamma1: float,
    epsilon: float,
    rho: float,
    *,
    inertia: InertiaBound | None = None,
    velocity_bound: float | None = None,
    lmi: bool = True,
) -> RobustDeterministicDesign:
    """Section 3 design for ``robot``; ``velocity_bound`` (rad/s) adds the exact-Coriolis α3 check."""
    tm = {}
    t0 = time.perf_counter()
    ib = inertia or inertia_bound(robot)
    tm["inertia_bound_s"] = time.perf_counter() - t0
    spf = singular_perturbation_form(robot, ib.B_o)
    Q = np.asarray(Q, float)
    Q = np.diag(Q) if Q.ndim == 1 else Q
    Ab, Bb = spf.Abar, spf.Bbar
    A = {}
    lamF = np.linalg.eigvals(spf.F)
    A["1(i) F stable"] = _check(
        lamF.real.max() < 0, -lamF.real.max(), "margin = −max Re λ(F) (normalised by μ)"
    )
    A["1(ii) g2(·, μ=0) = 0"] = _check(True, 0.0, "the fast blocks are exactly linear in this model: g2 ≡ 0")
    lamA = np.linalg.eigvals(Ab)
    pbh = (
        min(
            np.linalg.svd(np.hstack([lam * np.eye(spf.n) - Ab, Bb]), compute_uv=False)[-1]
            for lam in lamA
            if lam.real >= 0
        )
        if np.any(lamA.real >= 0)
        else np.inf
    )
    A["2(i) (Ā, B̄) stabilizable"] = _check(pbh > 1e-9, pbh, "margin = min σ_min[λI − Ā, B̄] over Re λ ≥ 0")
    r2 = np.linalg.norm(spf.S - spf.C @ spf.A21 - np.eye(spf.n))
    A["2(ii) S − C A21 = I"] = _check(r2 < 1e-8, -r2, "sensor DC gains must be 1")
    r3 = np.linalg.norm(spf.C @ spf.B2)
    A["2(iii) C B2 = 0"] = _check(r3 < 1e-12, -r3, "")
    qmin = np.linalg.eigvalsh(0.5 * (Q + Q.T)).min()
    A["design Q symmetric positive definite"] = _check(np.allclose(Q, Q.T) and qmin > 0, qmin, "")
    A["design γ0 > 0 (λ(Ā) not in C⁻)"] = _check(gamma0 > 0 or lamA.real.max() < 0, gamma0, "")
    t0 = time.perf_counter()
    K = riccati(Ab, Bb, Q, gamma0)
    tm["riccati_s"] = time.perf_counter() - t0
    res = np.linalg.norm(K @ Ab + Ab.T @ K + Q - 2 * gamma0 * K @ Bb @ Bb.T @ K) / np.linalg.norm(Q)
    Kbar = Bb.T @ K
    # Assumption 3: ḡ = [0; ω̇d − B_o E u + B(θ)(v + f)] is matched (d ≡ 0 → α1 = α2 = 0).
    Kinv = np.linalg.inv(K)
    rhs = np.min(np.linalg.eigvals(Q @ Kinv).real) / (
        2 * np.linalg.norm(K, 2) ** 0.5 * np.linalg.norm(Kinv, 2) ** 0.5
    )
    Bmax = ib.lambda_max
    a3 = Bmax * np.max(robot.viscous) / ib.B_o
    alphas = {
        "alpha1": 0.0,
        "alpha2": 0.0,
        "alpha3": a3,
        "beta": ib.beta,
        "rhs_3iv": rhs,
        "coriolis": "paper's approximation v(θ, ω) ≈ v(θd, ωd): Coriolis enters α4 only",
    }
    lhs = 0.0 + a3 * np.linalg.norm(Bb, 2)
    A["3(iv) α1 + α3||B̄|| < λmin(QK⁻¹)/(2||K||^½||K⁻¹||^½)"] = _check(
        lhs < rhs, rhs - lhs, f"lhs {lhs:.4g}, rhs {rhs:.4g} (Coriolis approximated by v(θd, ωd))"
    )
    A["3 β < 1"] = _check(ib.beta < 1, 1 - ib.beta, f"β = {ib.beta:.5f}")
    if velocity_bound is not None:
        # without the approximation: v(θ, ωd − xω) − v(θ, ωd) is bounded by sup||∂v/∂ω|| ||xω|| for
        # |ω_i| ≤ velocity_bound, so α3 gains that slope (the full payload gives the largest h).
        heavy = robot.with_payload(robot.params.payload_mass_max)
        w = velocity_bound
        jac = max(
            np.linalg.norm(heavy.coriolis_jacobian([0.0, np.pi / 2], [s1 * w, s2 * w]), 2)
            for s1 in (-1, 1)
            for s2 in (-1, 1)
        )
        a3x = Bmax * (jac + np.max(robot.viscous)) / ib.B_o
        lhs_x = a3x * np.linalg.norm(Bb, 2)
        alphas["alpha3_exact_coriolis"] = a3x
        alphas["velocity_bound"] = w
        alphas["lhs_3iv_exact_coriolis"] = lhs_x
    t0 = time.perf_counter()
    G1 = (gamma0 / (1.0 - ib.beta), np.inf) if ib.beta < 1 else (np.inf, np.inf)
    Fz = F_tilde(spf, Kbar, 0.0)
    G2 = stable_intervals(Fz, F_tilde(spf, Kbar, 1.0) - Fz, 0.0, np.inf)
    Gs = intersect([G1], G2)
    tm["gamma_sets_s"] = time.perf_counter() - t0
    A["4 Γ* non-empty"] = _check(bool(Gs), (Gs[-1][1] - Gs[0][0]) if Gs else -1.0, "")
    in_gs = any(a < gamma1 < b for a, b in Gs)
    A["γ1 ∈ Γ*"] = _check(in_gs, (gamma1 - Gs[0][0]) if Gs else -1.0, "margin = γ1 − inf Γ*")
    t0 = time.perf_counter()
    rl, _ = rho_bound_lyapunov(spf, Kbar, gamma1, epsilon)
    tm["rho_bound_lyapunov_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rm, info = rho_bound_lmi(spf, Kbar, gamma1, epsilon) if lmi else (np.nan, {"status": "skipped"})
    tm["rho_bound_lmi_s"] = time.perf_counter() - t0
    best = np.nanmax([rl, rm])
    A["(3.12) 0 ≤ ρ < bound"] = _check(0 <= rho < best, best - rho, f"Lyapunov P: {rl:.4g}; LMI P: {rm:.4g}")
    return RobustDeterministicDesign(
        Q, gamma0, gamma1, epsilon, rho, ib, spf, K, Kbar, float(res), alphas, A, G1, G2, Gs, rl, rm, info, tm
    )
