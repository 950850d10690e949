"""The design's bounds: ρ of eq (3.12) (Lyapunov and LMI P), μ* of the linear loop, Khalil's μ bound."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from servosynth.synthesis.robust_deterministic.loop import F_tilde, closed_loop_blocks, full_loop
from servosynth.synthesis.robust_deterministic.stable_intervals import stable_above


def linear_mu_star(spf, Kbar, gain) -> float:
    """Largest μ* (s) with the linear loop stable for all μ in (0, μ*) (``inf`` if never unstable)."""
    p = stable_above(*full_loop(spf, Kbar, gain))  # the loop is A(μ) = As + p Af with p = 1/μ
    return np.inf if p == 0.0 else 1.0 / p


def _lmi_solve(problem) -> dict:
    import cvxpy as cp

    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:  # pragma: no cover - reported, not raised
        return {"status": f"solver error: {exc}", "iterations": None}
    it = getattr(problem.solver_stats, "num_iters", None)
    return {"status": problem.status, "iterations": it, "solver": "cvxpy/CLARABEL"}


def rho_bound_lyapunov(spf, Kbar, gamma1: float, epsilon: float) -> tuple[float, np.ndarray]:
    """Eq (3.12) with ``P F̃(γ1) + F̃ᵀ P = −I``: ``ρ < ε / (2 ||P F B2 B̄ᵀK|| ||C||)``."""
    Ft = F_tilde(spf, Kbar, gamma1)
    P = solve_continuous_lyapunov(Ft.T, -np.eye(spf.p))
    den = 2.0 * np.linalg.norm(P @ spf.F @ spf.B2 @ Kbar, 2) * np.linalg.norm(spf.C, 2)
    return (epsilon / den if den > 0 else np.inf), P


def rho_bound_lmi(spf, Kbar, gamma1: float, epsilon: float) -> tuple[float, dict]:
    """Least conservative (3.12) over every P the argument admits: ``P ≻ 0``, ``P F̃ + F̃ᵀP ⪯ −I``.

    The bound comes from ``V = ηᵀPη`` with the nonlinear part ``p_n = −σ K̄ z``, ``σ ∈ [0, ρ/ε]``:
    ``V̇ ≤ −|η|² + 2 (ρ/ε) ||P F B2 K̄|| ||C|| |η|²``; any P with ``P F̃ + F̃ᵀ P ⪯ −I`` serves, so
    minimise ``||P F B2 K̄||`` (a spectral norm, as an LMI) over them.
    """
    import cvxpy as cp

    p = spf.p
    Ft = F_tilde(spf, Kbar, gamma1)
    W = spf.F @ spf.B2 @ Kbar
    P = cp.Variable((p, p), symmetric=True)
    t = cp.Variable()
    MW = P @ W
    k = W.shape[1]
    lyap = P @ Ft + Ft.T @ P
    cons = [
        P >> 1e-9 * np.eye(p),
        0.5 * (lyap + lyap.T) << -np.eye(p),
        cp.bmat([[t * np.eye(p), MW], [MW.T, t * np.eye(k)]]) >> 0,
    ]
    info = _lmi_solve(cp.Problem(cp.Minimize(t), cons))
    if P.value is None:
        return np.nan, info
    norm = np.linalg.norm(P.value @ W, 2)
    info["norm_PFB2K"] = float(norm)
    return epsilon / (2.0 * norm * np.linalg.norm(spf.C, 2)), info


def khalil_mu_bound(spfs, Kbar, gain: float) -> tuple[float, dict]:
    """Sufficient μ bound for the linear loop from Khalil's composite-Lyapunov theorem.

    H. K. Khalil, *Nonlinear Systems*, 3rd ed., Theorem 11.3: with ``ẋ = A0 x + Axy η``,
    ``μ η̇ = G η − μ H ẋ`` (η = y − h(x), h = H x), ``V = xᵀP1x`` and ``W = ηᵀP2η`` satisfying
    ``A0ᵀP1 + P1A0 ⪯ −α1 I``, ``GᵀP2 + P2G = −α2 I`` and the interconnection bounds
    β1 = 2||P1 Axy||, β2 = 2||P2 H A0||, γ = λmax(−sym(2 P2 H Axy)), the origin is exponentially stable
    for ``μ < α1 α2 / (α1 γ + β1 β2)``. ``spfs`` are frozen-inertia forms (grid over θ2, payload);
    P1 is common to all of them (LMI), P2, G and H do not depend on the inertia, so the bound also holds
    when B(θ) varies in time over the grid points.
    """
    import cvxpy as cp

    blocks = [closed_loop_blocks(s, Kbar, gain) for s in spfs]
    _, _, D, G = blocks[0]
    H = -np.linalg.solve(G, D)
    A0s = [Axx + Axy @ H for Axx, Axy, _, _ in blocks]
    n = A0s[0].shape[0]
    P1 = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    cons = [P1 >> np.eye(n) * 1e-9, P1 << t * np.eye(n)]
    cons += [A0.T @ P1 + P1 @ A0 << -np.eye(n) for A0 in A0s]
    info = _lmi_solve(cp.Problem(cp.Minimize(t), cons))
    if P1.value is None:
        return 0.0, info
    P1v = P1.value
    alpha1 = min(-np.max(np.linalg.eigvalsh(A0.T @ P1v + P1v @ A0)) for A0 in A0s)
    P2 = solve_continuous_lyapunov(G.T, -np.eye(G.shape[0]))
    alpha2 = 1.0
    beta1 = max(2 * np.linalg.norm(P1v @ Axy, 2) for _, Axy, _, _ in blocks)
    beta2 = max(2 * np.linalg.norm(P2 @ H @ A0, 2) for A0 in A0s)
    gam = 0.0
    for _, Axy, _, _ in blocks:
        M = P2 @ H @ Axy
        gam = max(gam, np.max(np.linalg.eigvalsh(-(M + M.T))))
    mu = alpha1 * alpha2 / (alpha1 * gam + beta1 * beta2)
    info.update(alpha1=float(alpha1), alpha2=alpha2, beta1=float(beta1), beta2=float(beta2), gamma=float(gam))
    return float(mu), info
