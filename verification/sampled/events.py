"""Locating events: the earliest root of the event polynomials over one substep, for one run or many."""

from __future__ import annotations

import functools

import numpy as np

SIG = np.linspace(0.0, 1.0, 17)
SIG_POW = SIG[:, None] ** np.arange(121)
EXPONENTS = np.arange(200.0)  # exponents and derivative factors of the Taylor polynomials


def horner(x: float, c: list) -> float:
    """``sum_k c[k] x^k`` in plain floats, in numpy ``polyval``'s order (same bits, no array overhead
    inside ``brentq``)."""
    r = c[-1]
    for a in c[-2::-1]:
        r = a + r * x
    return r


def bracketed_root(c: list, a: float, b: float, pa: float, pb: float) -> float:
    """Root in ``[a, b]`` of the polynomial ``c`` (ascending) with ``pa = p(a) > 0 > pb = p(b)``:
    Newton steps on ``p`` and ``p'`` by one Horner pass, kept inside the shrinking bracket
    (bisection otherwise), until a step is below ``1e-16 + 2e-16 |x|``."""
    x = a + pa * (b - a) / (pa - pb)  # secant start
    for _ in range(200):
        p, dp = c[-1], 0.0
        for ck in c[-2::-1]:
            dp = dp * x + p
            p = p * x + ck
        if p == 0.0:
            return x
        if p > 0.0:
            a = x
        else:
            b = x
        xn = x - p / dp if dp != 0.0 else 0.5 * (a + b)
        if not a <= xn <= b:
            xn = 0.5 * (a + b)
        if abs(xn - x) <= 1e-16 + 2e-16 * abs(x) or b - a <= 1e-16 + 2e-16 * abs(x):
            return xn
        x = xn
    return x


def earliest_root(C: np.ndarray):
    """Earliest ``(sigma, j)`` in (0, 1] where polynomial ``j`` (coefficients ``C[:, j]``,
    ascending, positive just after 0) reaches 0, or None."""
    K = C.shape[0]
    P = SIG_POW[:, :K]
    dC = C[1:] * EXPONENTS[1:K, None]
    g = P @ C
    dg = P[:, : K - 1] @ dC
    ga, gb, da, db = g[:-1], g[1:], dg[:-1], dg[1:]
    if g[1:].min() > 0:  # no sign change: only a dip (slope - then +) can hide a root
        dips = (da < 0) & (db > 0)
        if not dips.any():
            return None
    h = SIG[1]
    cross = (ga > 0) & (gb <= 0)
    dip = (ga > 0) & (gb > 0) & (da < 0) & (db > 0) & (np.minimum(ga + da * h, gb - db * h) < 0)
    cand = cross | dip
    if not cand.any():
        return None
    best = None
    for p, j in zip(*np.nonzero(cand), strict=True):
        a, b = SIG[p], SIG[p + 1]
        if best is not None and a >= best[0]:
            continue
        c = C[:, j].tolist()
        if not cross[p, j]:
            from scipy.optimize import brentq  # a dip is rare: scipy only then

            sm = brentq(horner, a, b, args=(dC[:, j].tolist(),), xtol=1e-16, rtol=1e-15)
            fm = horner(sm, c)
            if fm > 0:
                continue
            b, gb_ = sm, fm
        else:
            gb_ = gb[p, j]
        s = bracketed_root(c, a, b, ga[p, j], gb_) if gb_ < 0 else b
        if best is None or s < best[0]:
            best = (s, int(j))
    return best


def bracketed_roots(c, a, b, pa, pb):
    """:func:`bracketed_root` for many polynomials at once: rows of
    ``c`` (ascending coefficients), brackets ``[a, b]`` with ``p(a) = pa > 0 > pb = p(b)``. Plain Newton
    steps from the secant point first (a few suffice on these short brackets); a pair that does not
    settle inside its bracket goes through the scalar routine's bracketed iteration."""
    n, K = c.shape
    CD = np.zeros((n, 2, K))  # the polynomial and its derivative
    CD[:, 0] = c
    CD[:, 1, :-1] = c[:, 1:] * EXPONENTS[1:K]
    x0 = a + pa * (b - a) / (pa - pb)
    x = x0
    X = np.ones((n, K))
    for _ in range(6):
        X[:, 1:] = x[:, None]
        np.cumprod(X, axis=1, out=X)
        pd = np.einsum("ijk,ik->ij", CD, X)
        step = pd[:, 0] / np.where(pd[:, 1] != 0.0, pd[:, 1], np.inf)
        x = x - step
        if np.all(np.abs(step) <= 1e-16 + 2e-16 * np.abs(x)):
            break
    bad = ~((a < x) & (x < b) & (np.abs(step) <= 1e-16 + 2e-16 * np.abs(x)))
    if bad.any():
        x[bad] = bracketed_newton(CD[bad], x0[bad], a[bad], b[bad])
    return x


def bracketed_newton(CD, x, a, b):
    """The scalar routine's iteration: Newton kept strictly inside the shrinking bracket."""
    out = x.copy()
    act = np.arange(x.size)
    X = np.ones((x.size, CD.shape[2]))
    for _ in range(200):
        X[:, 1:] = x[:, None]
        np.cumprod(X, axis=1, out=X)
        pd = np.einsum("ijk,ik->ij", CD, X)
        p, dp = pd[:, 0], pd[:, 1]
        up = p > 0.0
        a = np.where(up, x, a)
        b = np.where(up, b, x)
        mid = 0.5 * (a + b)
        # a zero slope gives xn = x, now an end of the bracket: bisect
        xn = x - p / np.where(dp != 0.0, dp, np.inf)
        # strictly inside: an end of the bracket is already known not to be the root (and Newton
        # steps that bounce between two ends a few ulp apart would not stop)
        xn = np.where((a < xn) & (xn < b), xn, mid)
        tol = 1e-16 + 2e-16 * np.abs(x)
        zero = p == 0.0
        stop = zero | (np.abs(xn - x) <= tol) | (b - a <= tol)
        res = np.where(zero, x, xn)
        if stop.all():
            out[act] = res
            return out
        if stop.any():
            out[act[stop]] = res[stop]
            keep = ~stop
            act, xn, a, b, CD, X = act[keep], xn[keep], a[keep], b[keep], CD[keep], X[keep]
        x = xn
    out[act] = x
    return out


def earliest_roots(C: np.ndarray):
    """:func:`earliest_root` for a stack ``C`` (f, K, E) of event
    polynomials. Returns ``(status, sigma, row)``: status 0 no root in (0, 1], 1 root ``sigma`` of
    ``row``, 2 a tangential dip comes first (left to the scalar code)."""
    f, K, _ = C.shape
    P2 = scan_matrix(K)
    gd = P2 @ C  # values and slopes on the 17-point grid
    n = SIG.size
    g, dg = gd[:, :n], gd[:, n:]
    ga, gb, da, db = g[:, :-1], g[:, 1:], dg[:, :-1], dg[:, 1:]
    pos = (ga > 0) & (gb > 0)
    cross = (ga > 0) & (gb <= 0)
    dip = pos & (da < 0) & (db > 0)
    if dip.any():
        h = SIG[1]
        dip &= np.minimum(ga + da * h, gb - db * h) < 0
    n_int = n - 1
    cp = cross.any(axis=2)
    pc = np.where(cp.any(axis=1), cp.argmax(axis=1), n_int)
    status = (pc < n_int).astype(int)
    if dip.any():
        dp = dip.any(axis=2)
        pd = np.where(dp.any(axis=1), dp.argmax(axis=1), n_int)
        status[(pd < n_int) & (pd <= pc)] = 2  # a dip no earlier crossing rules out
    sigma, row = np.zeros(f), np.zeros(f, int)
    rr = np.flatnonzero(status == 1)
    if rr.size:
        p = pc[rr]
        pr, pj = np.nonzero(cross[rr, p, :])
        run, pp = rr[pr], p[pr]
        a, b = SIG[pp], SIG[pp + 1]
        pa, pb = ga[run, pp, pj], gb[run, pp, pj]
        s = b.copy()
        neg = pb < 0
        if neg.any():
            s[neg] = bracketed_roots(C[run[neg], :, pj[neg]], a[neg], b[neg], pa[neg], pb[neg])
        S = np.full((rr.size, C.shape[2]), np.inf)
        S[pr, pj] = s
        j = S.argmin(axis=1)  # the earliest; on a tie the first row, as the scalar scan
        sigma[rr], row[rr] = S[np.arange(rr.size), j], j
    return status, sigma, row


@functools.cache
def scan_matrix(K: int) -> np.ndarray:
    """Values and slopes of a degree ``K - 1`` polynomial on the scalar scan's 17 points: (34, K)."""
    P = SIG_POW[:, :K]
    D = np.zeros_like(P)
    D[:, 1:] = P[:, : K - 1] * EXPONENTS[1:K]
    return np.vstack([P, D])
