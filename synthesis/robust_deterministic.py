"""Robust deterministic control of a singularly perturbed robot model (Kang, Horowitz, Leitmann).

C. G. Kang, R. Horowitz, G. Leitmann, "Robust Deterministic Control for Robotic Manipulators with
Uncertainties": singular-perturbation form (3.2)-(3.4) built from the rigid arm and its parasitic
actuator/sensor blocks (4.19)-(4.26), B_o and β of eq (4.28), Riccati eq (3.7), Assumptions 1-4, the sets
Γ1, Γ2, Γ* (Γ2 exactly, from eigenvalue crossings), the ρ bound of eq (3.12) (Lyapunov P, and the least
conservative P from an LMI), μ* of the linear part by eigenvalues, a sufficient μ bound from Khalil's
composite-Lyapunov theorem, the control law (3.8)-(3.11) and its ZOH version with computational delay.

State ordering: slow x = [θd1-θ1, θd2-θ2, ωd1-ω1, ωd2-ω2] as in eq (4.13) (all position errors, then all
velocity errors), so the paper's Q = diag(q1, q2, q3, q4) weighs (θ1, θ2, ω1, ω2) errors. Fast
y = [position sensors (joint 1, 2), velocity sensors (joint 1, 2), actuators (joint 1, 2)]; the prefilters
G_θd, G_ωd are taken equal to the sensor models ("a convenient factor" of G_θ, G_ω: the whole of it), so
ΔG = 0 and the prefilter-mismatch states y_θ̂, y_ω̂ of (4.23)-(4.24) are absent. Each parasitic block is
normalised by the arm's μ: ``μ ẏ_i = Fn_i (y_i + Fn_i^-1 bn_i w_i)`` so F = diag(Fn_i), A21 and B2 are
the blocks' ``Fn^-1 bn``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import eig, schur, solve_continuous_are, solve_continuous_lyapunov
from scipy.linalg.lapack import dtrsyl as trsyl

from servosynth.plants.kang_scara import KangScara
from servosynth.plants.linear import zoh

# --------------------------------------------------------------------------------------------------
# B_o, β (eq 4.28)
# --------------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------------
# Exact stability intervals of an affine matrix family
# --------------------------------------------------------------------------------------------------


def _antisym_sum(A: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """``X -> A X + X Aᵀ`` on antisymmetric X (coordinates X[p, q], p < q): eigenvalues λi + λj, i < j.

    Column (p, q) is ``a_p e_qᵀ − a_q e_pᵀ + e_p a_qᵀ − e_q a_pᵀ`` read off above the diagonal; ``rows``
    (sorted coordinates) builds only those rows.
    """
    n = A.shape[0]
    iu, ju = np.triu_indices(n, 1)
    m = iu.size
    pos = np.arange(m)
    if rows is not None:
        pos = np.full(m, -1)
        pos[rows] = np.arange(len(rows))
    idx = np.zeros((n, n), int)
    idx[iu, ju] = pos
    R = np.arange(n)[:, None]
    C = np.broadcast_to(np.arange(m), (n, m))
    P, Q = np.broadcast_to(iu, (n, m)), np.broadcast_to(ju, (n, m))
    Rb = np.broadcast_to(R, (n, m))
    L = np.zeros((m if rows is None else len(rows), m))
    # within one term the (row, column) pairs are distinct, so += accumulates correctly
    for r, s, val, keep in (
        (Rb, Q, A[:, iu], R < Q),
        (Q, Rb, -A[:, iu], R > Q),
        (Rb, P, -A[:, ju], R < P),
        (P, Rb, A[:, ju], R > P),
    ):
        i = idx[r[keep], s[keep]]
        ok = i >= 0
        L[i[ok], C[keep][ok]] += val[keep][ok]
    return L


def _real_pencil_roots(M0: np.ndarray, M1: np.ndarray) -> np.ndarray:
    """Real finite p with ``det(M0 + p M1) = 0``."""
    if M0.size == 0:
        return np.zeros(0)
    w, v = eig(M0, -M1, homogeneous_eigvals=True, right=True)
    a, b = w
    scale = np.abs(a) + np.abs(b)
    ok = np.abs(b) > 1e-10 * scale
    p = a[ok] / b[ok]
    real = np.abs(p.imag) <= 1e-7 * np.maximum(1.0, np.abs(p))
    return np.sort(p[real].real)


def _numerical_rank(A: np.ndarray) -> int:
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > A.shape[0] * np.finfo(float).eps * s[0])) if s.size and s[0] > 0 else 0


def _pair_crossings(A0: np.ndarray, A1: np.ndarray) -> np.ndarray:
    """Real p where two eigenvalues of ``A0 + p A1`` sum to zero (a pair at ±jω among them).

    The roots of ``det(L(A0) + p L(A1)) = 0`` with L the antisymmetric Kronecker sum (order N(N−1)/2),
    all of them, computed from the low rank of the family: in a basis whose first r vectors span the
    range of the rank-r matrix B1 (A1, or A0 with t = 1/p when A0 has the lower rank), L(B1) has nonzero
    rows only at the coordinates (i, j) with i < r, so with a shift t0 the roots are ``t0 − 1/κ`` for
    the eigenvalues κ of a matrix of order r(N−1) − r(r−1)/2 (106 instead of 406 for the SCARA loop
    whose slow part has rank 4), instead of a generalised eigenproblem of the full order.
    """
    n = A0.shape[0]
    if n < 2:
        return np.zeros(0)
    r0, r1 = _numerical_rank(A0), _numerical_rank(A1)
    swap = r0 < r1
    B0, B1, r = (A1, A0, r0) if swap else (A0, A1, r1)
    if r == 0:
        return np.zeros(0)
    nz = np.flatnonzero(np.any(B1 != 0.0, axis=1))
    if nz.size == r:  # B1 has r nonzero rows (a structured family): a permutation, exact
        perm = np.concatenate([nz, np.setdiff1d(np.arange(n), nz)])
        B0, B1 = B0[np.ix_(perm, perm)], B1[np.ix_(perm, perm)]
    else:
        U = np.linalg.svd(B1)[0]
        U[np.abs(U) < 1e-18] = 0.0  # such leftovers underflow to subnormals in the LU, 100x slower
        B0, B1 = U.T @ B0 @ U, U.T @ B1 @ U
        B1[r:] = 0.0
    rows = np.nonzero(np.triu_indices(n, 1)[0] < r)[0]
    # shift t0: roots a few decades either side of it come out accurately, and S = L(B0 + t0 B1) is
    # best conditioned where the pair sums λi + λj (its eigenvalues) stay farthest from zero, which is
    # also where the slow and fast parts interact; so pick the best-separated of a decade grid
    tri = np.triu_indices(n, 1)

    def separation(t):
        lam = np.linalg.eigvals(B0 + t * B1)
        return np.min(np.abs((lam[:, None] + lam[None, :])[tri])) / max(np.max(np.abs(lam)), 1e-300)

    scale = np.linalg.norm(B0) / np.linalg.norm(B1)
    t0 = max((scale * 10.0**k for k in (-2, -1, 0)), key=separation)
    # κ: eigenvalues of K = W S⁻¹ E, W = L(B1)[rows], S = L(B0 + t0 B1), E = I[:, rows]. Column (p, q)
    # of S⁻¹ E is the antisymmetric X with A X + X Aᵀ = e_p e_qᵀ − e_q e_pᵀ, A = B0 + t0 B1: one
    # eigendecomposition of A (or, if its eigenvectors are ill-conditioned, one Bartels-Stewart solve per
    # column on its real Schur form): small LAPACK calls, where an LU of the order-406 S would be
    # threaded BLAS, which crawls on a busy machine
    A = B0 + t0 * B1
    P, Q = tri[0][rows], tri[1][rows]
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e4:  # diagonalisable and well conditioned: X̂ = V⁻¹ Y V⁻ᵀ / (λi + λj)
        Vi = np.linalg.inv(V)
        vp, vq = Vi[:, P].T, Vi[:, Q].T
        Yh = vp[:, :, None] * vq[:, None, :] - vq[:, :, None] * vp[:, None, :]
        X = (V @ (Yh / (lam[:, None] + lam[None, :])) @ V.T).real
    else:
        T, Zs = schur(A)
        zp, zq = Zs[P], Zs[Q]
        Ys = zp[:, :, None] * zq[:, None, :] - zq[:, :, None] * zp[:, None, :]
        X = np.empty_like(Ys)
        for c in range(Ys.shape[0]):
            x, sc, _ = trsyl(T, T, Ys[c], tranb="T")
            X[c] = x / sc
        X = Zs @ X @ Zs.T
    LX = B1 @ X + X @ B1.T
    kappa = np.linalg.eigvals(LX[:, P, Q].T)
    kappa = kappa[np.abs(kappa) > 1e-14 * np.max(np.abs(kappa), initial=0.0)]
    t = t0 - 1.0 / kappa
    # generous: a complex root kept as a candidate only costs one more stability test
    t = t[np.abs(t.imag) <= 1e-6 * np.maximum(1.0, np.abs(t))].real
    if swap:  # t = 1/p: roots at t = 0 are p = ∞ (rounded to ±1e13 or so); p = 0 stays a candidate edge
        t = t[np.abs(t) > 1e-10 * t0]
        t = np.concatenate([1.0 / t, [0.0]])
    return np.sort(t)


def _crossing_residual(A0, A1, p: float) -> float:
    """Spectral abscissa of ``A0 + p A1``: zero where stability changes."""
    return float(np.max(np.linalg.eigvals(A0 + p * A1).real))


def _polish(A0, A1, p: float) -> float:
    """Secant steps on the crossing eigenvalue's real part; kept if they stay within 1e-5 of ``p``."""
    x0, x1 = p, p * (1 + 1e-7) if p else 1e-12
    g0, g1 = _crossing_residual(A0, A1, x0), _crossing_residual(A0, A1, x1)
    g_start = abs(g0)
    for _ in range(3):
        if g1 == g0:
            break
        x0, x1, g0 = x1, x1 - g1 * (x1 - x0) / (g1 - g0), g1
        g1 = _crossing_residual(A0, A1, x1)
    ok = np.isfinite(x1) and abs(x1 - p) <= 1e-5 * max(abs(p), 1e-300) and abs(g1) <= g_start
    return float(x1) if ok else float(p)


def _candidates(A0, A1, lo, hi, crossings: str = "structured") -> np.ndarray:
    """Every p in (lo, hi) where an eigenvalue of ``A0 + p A1`` can cross the imaginary axis, sorted."""
    if crossings == "dense":
        pairs = _real_pencil_roots(_antisym_sum(A0), _antisym_sum(A1))
    elif crossings == "structured":
        pairs = _pair_crossings(A0, A1)
    else:
        raise ValueError("crossings must be 'structured' or 'dense'")
    cand = np.concatenate([_real_pencil_roots(A0, A1), pairs])
    return np.unique(cand[(cand > lo) & (cand < hi)])


def _is_hurwitz(A) -> bool:
    return bool(np.max(np.linalg.eigvals(A).real) < 0)


def stable_intervals(
    A0, A1, lo: float = 0.0, hi: float = np.inf, *, crossings: str = "structured"
) -> tuple[tuple[float, float], ...]:
    """Exact union of the p-intervals in ``[lo, hi)`` on which ``A0 + p A1`` is Hurwitz.

    Stability can change only where an eigenvalue crosses the imaginary axis: a real one at 0
    (``det(A(p)) = 0``) or a pair at ±jω (``λi + λj = 0``, i.e. the antisymmetric Kronecker sum of A(p),
    affine in p, is singular). Every such crossing is computed (``crossings="structured"``: from the
    family's low rank, :func:`_pair_crossings`; ``"dense"``: one generalised eigenproblem of order
    N(N−1)/2, the slow reference), the stability of each piece between consecutive crossings is then
    tested once at an interior point, and the ends of the stable intervals are refined by secant steps.
    """
    A0, A1 = np.asarray(A0, float), np.asarray(A1, float)
    cand = _candidates(A0, A1, lo, hi, crossings)
    edges = np.concatenate([[lo], cand, [hi]])
    out: list[list[float]] = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        mid = 0.5 * (a + b) if np.isfinite(b) else (2.0 * a + 1.0 if a >= 0 else 0.5 * a)
        stable = _is_hurwitz(A0 + mid * A1)
        if stable and out and out[-1][1] == a:
            out[-1][1] = b
        elif stable:
            out.append([a, b])
    ends = {float(x) for x in cand}
    return tuple(tuple(_polish(A0, A1, x) if float(x) in ends else float(x) for x in iv) for iv in out)


def intersect(I1, I2) -> tuple[tuple[float, float], ...]:
    out = []
    for a1, b1 in I1:
        for a2, b2 in I2:
            a, b = max(a1, a2), min(b1, b2)
            if a < b:
                out.append((a, b))
    return tuple(out)


# --------------------------------------------------------------------------------------------------
# Design
# --------------------------------------------------------------------------------------------------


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


def linear_mu_star(spf, Kbar, gain) -> float:
    """Largest μ* (s) with the linear loop stable for all μ in (0, μ*) (``inf`` if never unstable)."""
    As, Af = full_loop(spf, Kbar, gain)
    # the last interval of stable_intervals(As, Af) in p = 1/μ, found from the top: every crossing is
    # computed, but only the pieces down to the first unstable one are tested
    edges = np.concatenate([[0.0], _candidates(As, Af, 0.0, np.inf)])
    if not _is_hurwitz(As + (2.0 * edges[-1] + 1.0) * Af):
        return 0.0
    for i in range(len(edges) - 1, 0, -1):
        if not _is_hurwitz(As + 0.5 * (edges[i - 1] + edges[i]) * Af):
            return 1.0 / _polish(As, Af, float(edges[i]))
    return np.inf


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


# --------------------------------------------------------------------------------------------------
# Control law
# --------------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------------
# Whole design
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AssumptionCheck:
    """``holds``; ``margin`` > 0 for an inequality with room (rhs − lhs), −|residual| for an identity."""

    holds: bool
    margin: float
    detail: str = ""


@dataclass(frozen=True)
class RobustDeterministicDesign:
    """Everything section 3 defines for one parameter set (see module docstring for orderings)."""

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


def frozen_forms(
    robot: KangScara, theta2_grid, payload_grid
) -> list[tuple[float, float, SingularPerturbationForm]]:
    out = []
    for m in payload_grid:
        r = robot.with_payload(m)
        for t2 in theta2_grid:
            out.append((float(t2), float(m), singular_perturbation_form(robot, r.inverse_inertia([0.0, t2]))))
    return out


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
