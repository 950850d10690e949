"""The event kernel of the sampled-data simulator, shared by one run and the lockstep batch.

Within a mode the event functions (a sliding velocity, a stuck element's torque margin, a gear's
contact gap) are exact polynomials in the substep fraction ``sigma`` (the Taylor series of the exact
solution); they are positive inside the mode. The kernel:

* :func:`substep_flags`: which substeps of the event-detection grid may hold an event (a sign change,
  a value reaching 0, or a dip between two positive values that the tangents say may cross);
* :func:`leaving_rows`: event rows already at or below 0 that the mode has left (beyond round-off);
* :func:`earliest_roots`: each run's earliest root in (0, 1] (a 17-point scan, then Newton inside the
  first bracket; a dip that comes first is searched run by run);
* :func:`violations` and :func:`pick`: the consistent mode after an event (stuck torques within their
  levels, elements sliding from rest accelerating the way they slide), fewest sliding elements first.

Every function takes a leading axis of runs (one run is a stack of one), so both paths make the same
decisions by the same code; only how a bracketed root is polished depends on how many there are
(plain floats for a few, numpy for many: they agree to the root tolerance ``1e-16 + 2e-16 sigma``).
"""

from __future__ import annotations

import numpy as np

SIG = np.linspace(0.0, 1.0, 17)  # the scan's points in a substep
SIG_POW = SIG[:, None] ** np.arange(121)
EXPONENTS = np.arange(200.0)  # exponents and derivative factors of the Taylor polynomials
_H = SIG[1]
_STARTS, _ENDS = SIG[:-1], SIG[1:]  # of the scan's substeps
# up to this many brackets are polished in plain floats (numpy calls cost more than their arithmetic)
_FEW = 8


def substep_flags(Ga, Gb, Da, Db, h):
    """Substeps that may hold an event: values ``Ga``, ``Gb`` and slopes ``Da``, ``Db`` of the event rows
    at the start and end of each substep (shapes (..., m, E)), ``h`` the substep length (broadcast)."""
    flag = (Gb < 0) | ((Ga > 0) & (Gb == 0))
    dip = (Da < 0) & (Db > 0)
    if dip.any():
        flag |= dip & (np.minimum(Ga + Da * h, Gb - Db * h) < 0)
    return flag


def leaving_rows(g, slope, size_g, size_slope):
    """Event rows the mode has already left at a state: the value ``g`` clearly negative (beyond
    ``1e-12`` of its size ``|Phi| |z|``), or at or below 0 with a clearly negative slope (beyond ``1e-9``
    of ``|Phi M| |z|``; a row sitting at 0 may start with a round-off slope, just broken away)."""
    tol = 1e-12 * (size_g + 1e-300)
    dtol = 1e-9 * (size_slope + 1e-300)
    return (g < -tol) | ((g <= 0) & (slope < -dtol))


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


def bracketed_roots(c, a, b, pa, pb):
    """:func:`bracketed_root` for many polynomials at once: rows of ``c`` (ascending coefficients),
    brackets ``[a, b]`` with ``p(a) = pa > 0 > pb = p(b)``. Plain Newton steps from the secant point
    first (a few suffice on these short brackets); a pair that does not settle inside its bracket goes
    through the bracketed iteration."""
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
        x[bad] = _bracketed_newton(CD[bad], x0[bad], a[bad], b[bad])
    return x


def _bracketed_newton(CD, x, a, b):
    """:func:`bracketed_root`'s iteration on many polynomials: Newton kept strictly inside the
    shrinking bracket."""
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


def polish(c, a, b, pa, pb) -> np.ndarray:
    """Roots of the rows of ``c`` in their brackets (see :func:`bracketed_root`)."""
    if c.shape[0] <= _FEW:
        rows = zip(c.tolist(), a.tolist(), b.tolist(), pa.tolist(), pb.tolist(), strict=True)
        return np.array([bracketed_root(*r) for r in rows])
    return bracketed_roots(c, a, b, pa, pb)


def earliest_roots(C: np.ndarray):
    """Each run's earliest root in (0, 1] of its event polynomials.

    Parameters
    ----------
    C : ndarray, shape (runs, K, E)
        Ascending coefficients (in ``sigma``) of ``E`` polynomials per run, positive just after 0.

    Returns
    -------
    tuple or None
        None when no run has a root; else ``(runs, sigma, row)``: the runs that have one (ascending),
        their root and which polynomial (the first on a tie).
    """
    f, K, E = C.shape
    P = SIG_POW[:, :K]
    dC = C[:, 1:] * EXPONENTS[1:K, None]
    g = P @ C
    dg = P[:, : K - 1] @ dC
    gb, da, db = g[:, 1:], dg[:, :-1], dg[:, 1:]
    falling = (da < 0) & (db > 0)
    dips = falling.any()
    if not dips and gb.min() > 0:  # no sign change and no dip: no root
        return None
    ga = g[:, :-1]
    pos = ga > 0
    cross = pos & (gb <= 0)
    cp = cross.any(axis=2)
    has = cp.any(axis=1)
    by_one = ()
    if dips:
        n = SIG.size - 1
        dip = pos & (gb > 0) & falling & (np.minimum(ga + da * _H, gb - db * _H) < 0)
        dp = dip.any(axis=2)
        if dp.any():
            pc = np.where(has, cp.argmax(axis=1), n)  # each run's first crossing substep
            pd = np.where(dp.any(axis=1), dp.argmax(axis=1), n)
            one = pd <= np.minimum(pc, n - 1)  # a dip no earlier crossing rules out: run by run
            has &= ~one
            by_one = np.flatnonzero(one).tolist()
    rr = np.flatnonzero(has)
    sigma = row = np.empty(0)
    if rr.size:
        p = cp[rr].argmax(axis=1)
        pr, pj = np.nonzero(cross[rr, p])
        run, pp = rr[pr], p[pr]
        pa, pb = ga[run, pp, pj], gb[run, pp, pj]
        neg = pb < 0  # a value exactly 0 at the substep's end is the root
        if neg.all():
            s = polish(C[run, :, pj], _STARTS[pp], _ENDS[pp], pa, pb)
        else:
            s = _ENDS[pp]
            if neg.any():
                rn, pn, jn = run[neg], pp[neg], pj[neg]
                s[neg] = polish(C[rn, :, jn], _STARTS[pn], _ENDS[pn], pa[neg], pb[neg])
        if rr.size == pr.size:  # one crossing per run
            sigma, row = s, pj
        else:
            S = np.full((rr.size, E), np.inf)
            S[pr, pj] = s
            row = S.argmin(axis=1)  # the earliest; on a tie the first row
            sigma = S[np.arange(rr.size), row]
    if by_one:
        hits = [(r, _earliest_with_dips(C[r], dC[r], ga[r], gb[r], cross[r], dip[r])) for r in by_one]
        hits = [(r, h) for r, h in hits if h is not None]
        if hits:
            rr = np.concatenate([rr, [r for r, _ in hits]])
            sigma = np.concatenate([sigma, [h[0] for _, h in hits]])
            row = np.concatenate([row, [h[1] for _, h in hits]]).astype(int)
            o = np.argsort(rr, kind="stable")
            rr, sigma, row = rr[o], sigma[o], row[o]
    return (rr, sigma, row) if rr.size else None


def _earliest_with_dips(C, dC, ga, gb, cross, dip):
    """One run's earliest root when a dip comes first: substep by substep, a dip's minimum found on the
    derivative (``brentq``) and searched below it when it reaches 0."""
    best = None
    for p, j in zip(*np.nonzero(cross | dip), strict=True):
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


def violations(lam, sacc, free, levels, scale):
    """How far each candidate mode is from consistent at a state (0: consistent).

    ``lam`` (..., modes, elements): each friction element's holding torque in that mode (0 where it
    slides); ``sacc``: its velocity's acceleration times the direction it slides (0 where it is stuck);
    ``free`` (..., 1, elements): its velocity is exactly 0; ``levels``, ``scale`` (..., 1, elements): the
    friction levels and the deceleration a level alone gives. A stuck element counts
    ``(|lam| - level) / level`` above its level, one sliding from rest the wrong way
    ``-acceleration / scale``.
    """
    held = np.maximum(np.abs(lam) - levels, 0.0) / levels
    slid = (np.maximum(-sacc, 0.0) * free) / scale
    return (held + slid).sum(axis=-1)


def consistent(viol):
    """Violations within round-off (``1e-12``) of a consistent mode."""
    return viol <= 1e-12


def pick(viol, allowed=None):
    """Per run, the first :func:`consistent` candidate, else the least violating one; ``allowed`` masks
    candidates out."""
    good = consistent(viol)
    if allowed is not None:
        good &= allowed
    first = good.argmax(axis=-1)
    found = good.any(axis=-1)
    if found.all():
        return first
    if allowed is not None:
        viol = np.where(allowed, viol, np.inf)
    return np.where(found, first, viol.argmin(axis=-1))
