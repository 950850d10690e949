"""Exact stability intervals of an affine matrix family ``A0 + p A1``, from its eigenvalue crossings.

Kang's set Γ2 (the gains γ for which F̃(γ) is Hurwitz) and the μ* of the linear loop (stable for
p = 1/μ above a threshold) are both such intervals; stability changes only where a real eigenvalue
crosses 0 or a pair crosses at ±jω, and every such crossing is computed.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig, schur
from scipy.linalg.lapack import dtrsyl as trsyl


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


def stable_above(A0, A1) -> float:
    """The least ``p >= 0`` such that ``A0 + q A1`` is Hurwitz for every ``q > p``.

    The lower end of the last interval of :func:`stable_intervals` on ``[0, inf)``: ``inf`` when the
    family is unstable for large ``p``, 0 when it is stable on the whole half-line. Every crossing
    is computed, but only the pieces down from the top to the first unstable one are tested.
    """
    A0, A1 = np.asarray(A0, float), np.asarray(A1, float)
    edges = np.concatenate([[0.0], _candidates(A0, A1, 0.0, np.inf)])
    if not _is_hurwitz(A0 + (2.0 * edges[-1] + 1.0) * A1):
        return np.inf
    for i in range(len(edges) - 1, 0, -1):
        if not _is_hurwitz(A0 + 0.5 * (edges[i - 1] + edges[i]) * A1):
            return _polish(A0, A1, float(edges[i]))
    return 0.0
