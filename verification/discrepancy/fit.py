"""Fitting candidate effects through the simulation: a bounded multi-start 1-D search per candidate, a
joint bounded least-squares refit of every selected effect, the significance test, and intervals.

1-D fit: the residual sum of squares on a grid over the physical bounds (7 points, 13 where the
residual is piecewise constant in the parameter) plus the no-effect value; the best bracket refined
by bounded Brent search (``scipy.optimize.minimize_scalar``). Brent on the RSS stops at a step of the
search scale; near the floor a candidate's RSS can be a valley narrower than that (a noise-free
record's friction level: 4.49992 N for the true 4.5 N left 4 x the RMS), so fits compared with each
other are first polished (:func:`polish`: least squares on the residual itself). Joint refit:
``scipy.optimize.least_squares`` on every selected parameter scaled to [0, 1] of its bounds (log
where the candidate is log). Each evaluation is one replay.

Significance (likelihood ratio on coloured residuals): model error leaves residuals correlated from
sample to sample, so the chi-square test of white residuals would accept tiny systematic gains. The
lag-1 autocorrelation ``rho`` of the larger model's residual gives the effective number of
independent samples ``n_eff = n (1 - rho) / (1 + rho)``, and ``LR = n_eff ln(RSS0 / RSS1)`` is
compared with the chi-square quantile of the added parameters.

Intervals: Fisher information of the joint fit (its Jacobian), the variance inflated by ``n /
n_eff``; 95 % two-sided, in the parameter's units, clipped to the bounds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares, minimize_scalar
from scipy.stats import chi2

from servosynth.verification.discrepancy.effects import Candidate


@dataclass(frozen=True)
class Fit:
    """A fitted candidate: ``value`` (units ``unit``), residual ``rms`` and ``score`` (BIC on n_eff).

    ``interval`` is the 95 % confidence interval (None until a joint refit computed it).
    """

    candidate: Candidate = field(repr=False)
    value: float
    rms: float
    rss: float
    n: int
    score: float
    at_bound: bool
    n_evaluations: int
    status: str
    interval: tuple[float, float] | None = None
    found_by: str = "plant replay"

    @property
    def effect(self) -> str:
        return self.candidate.effect

    @property
    def parameter(self) -> str:
        return self.candidate.parameter

    @property
    def unit(self) -> str:
        return self.candidate.unit

    @property
    def where(self) -> str:
        return self.candidate.where

    @property
    def nominal(self) -> float:
        return self.candidate.nominal

    @property
    def bounds(self) -> tuple[float, float]:
        return self.candidate.bounds

    @property
    def parameters(self) -> dict[str, float]:
        return {self.parameter: float(self.value)}

    def as_dict(self) -> dict:
        return {
            "name": self.effect,
            "parameters": self.parameters,
            "rms": self.rms,
            "score": self.score,
            "where": self.where,
            "unit": self.unit,
            "bounds": list(self.bounds),
            "nominal": self.nominal,
            "at_bound": self.at_bound,
            "n_evaluations": self.n_evaluations,
            "status": self.status,
            "interval": list(self.interval) if self.interval else None,
            "found_by": self.found_by,
        }


def bic(rss: float, n: float, k: int) -> float:
    """Bayesian information criterion of a Gaussian fit with ``k`` free parameters on ``n`` samples."""
    if not np.isfinite(rss):
        return float("inf")
    return float(n * np.log(max(rss, 1e-300) / n) + k * np.log(max(n, 2.0)))


def effective_n(residual: np.ndarray) -> float:
    """``n (1 - rho) / (1 + rho)`` with ``rho`` the lag-1 autocorrelation of ``residual`` (>= 0)."""
    r = np.asarray(residual, float)
    r = r - r.mean()
    den = float(r @ r)
    rho = float(r[1:] @ r[:-1]) / den if den > 0 else 0.0
    rho = min(max(rho, 0.0), 0.999)
    return float(r.size * (1 - rho) / (1 + rho))


def lr_statistic(rss0: float, rss1: float, n_eff: float) -> float:
    if not (np.isfinite(rss0) and np.isfinite(rss1)) or rss1 <= 0:
        return 0.0 if not np.isfinite(rss1) else float("inf")
    return float(n_eff * np.log(rss0 / rss1))


def significant(rss0: float, rss1: float, n_eff: float, k: int = 1, alpha: float = 1e-3) -> bool:
    """Whether going from RSS ``rss0`` to ``rss1`` with ``k`` more parameters is a real improvement."""
    return lr_statistic(rss0, rss1, n_eff) > chi2.ppf(1.0 - alpha, k)


class Scale:
    """A candidate's value <-> s in [0, 1] of its bounds, spaced as the candidate's ``scale`` says."""

    A = float(np.log(1000.0))  # log0 / symlog: the smallest grid steps are ~1/1000 of the range

    def __init__(self, c: Candidate):
        self.kind = c.scale
        self.lo, self.hi = (float(b) for b in c.bounds)
        self.H = max(abs(self.lo), abs(self.hi))

    def back(self, s: float) -> float:
        s = float(np.clip(s, 0.0, 1.0))
        a = self.A
        if self.kind == "log":
            return float(self.lo * (self.hi / self.lo) ** s)
        if self.kind == "log0":
            return float(self.lo + (self.hi - self.lo) * np.expm1(a * s) / np.expm1(a))
        if self.kind == "symlog":
            return float(np.clip(self.H * np.sinh(a * (2 * s - 1)) / np.sinh(a), self.lo, self.hi))
        return float(self.lo + s * (self.hi - self.lo))

    def to(self, v: float) -> float:
        v = float(np.clip(v, self.lo, self.hi))
        a = self.A
        if self.kind == "log":
            return float(np.log(v / self.lo) / np.log(self.hi / self.lo))
        if self.kind == "log0":
            return float(np.log1p((v - self.lo) / (self.hi - self.lo) * np.expm1(a)) / a)
        if self.kind == "symlog":
            return float((np.arcsinh(v / self.H * np.sinh(a)) / a + 1) / 2)
        return float((v - self.lo) / (self.hi - self.lo))

    def slope(self, s: float) -> float:
        """d value / d s."""
        a = self.A
        if self.kind == "log":
            return self.back(s) * np.log(self.hi / self.lo)
        if self.kind == "log0":
            return (self.hi - self.lo) * a * np.exp(a * s) / np.expm1(a)
        if self.kind == "symlog":
            return self.H * 2 * a * np.cosh(a * (2 * s - 1)) / np.sinh(a)
        return self.hi - self.lo


def fit_candidate(
    cand: Candidate,
    rss_of: Callable[[float], float],
    n: int,
    n_eff: float,
    *,
    k: int = 1,
    n_grid: int | None = None,
) -> Fit:
    """Fit ``cand`` alone: ``rss_of(value)`` replays the model with the candidate at ``value``."""
    sc = Scale(cand)
    n_grid = n_grid or (7 if cand.convex else 13)
    grid = np.unique(np.concatenate([np.linspace(0.0, 1.0, n_grid), [sc.to(cand.nominal)]]))
    cache: dict[float, float] = {}

    def f(s):
        s = float(np.clip(s, 0.0, 1.0))
        if s not in cache:
            cache[s] = float(rss_of(sc.back(s)))
        v = cache[s]
        return v if np.isfinite(v) else 1e300

    vals = np.array([f(s) for s in grid])
    i = int(np.argmin(vals))
    status = "grid"
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if b > a:
        res = minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": 2e-5})
        status = "brent converged" if res.success else f"brent: {res.message}"
    s_best = min(cache, key=cache.get)
    rss = cache[s_best]
    return Fit(
        cand,
        sc.back(s_best),
        float(np.sqrt(rss / n)) if np.isfinite(rss) else float("inf"),
        rss,
        n,
        bic(rss * n_eff / n, n_eff, k),
        bool(min(s_best, 1.0 - s_best) < 1e-3),
        len(cache),
        status,
    )


def polish(fit: Fit, residual_of: Callable[[float], np.ndarray], n_eff: float, *, k: int = 1) -> Fit:
    """``fit`` refined by bounded least squares on the residual (``residual_of(value)``) from its value;
    kept as it was when that does not lower the RSS."""
    c = fit.candidate
    jf = refit([c], {c: fit.value}, lambda vals: residual_of(vals[c]), intervals=False)
    if not jf.rss < fit.rss:
        return fit
    return replace(
        fit,
        value=jf.values[c],
        rss=jf.rss,
        rms=float(np.sqrt(jf.rss / fit.n)),
        score=bic(jf.rss * n_eff / fit.n, n_eff, k),
        n_evaluations=fit.n_evaluations + jf.n_evaluations,
        status=f"{fit.status}; polished by {jf.status}",
    )


@dataclass(frozen=True)
class JointFit:
    values: dict  # Candidate -> value
    rss: float
    residual: np.ndarray
    intervals: dict  # Candidate -> (lo, hi)
    status: str
    n_evaluations: int


def refit(
    cands: list[Candidate],
    start: dict,
    residual_of: Callable[[dict], np.ndarray],
    *,
    max_nfev: int | None = None,
    intervals: bool = True,
) -> JointFit:
    """Joint bounded least squares of ``cands`` from ``start`` (Candidate -> value)."""
    scales = [Scale(c) for c in cands]
    n_calls = 0

    def values_of(x):
        return {c: s.back(xi) for c, s, xi in zip(cands, scales, x, strict=True)}

    def fun(x):
        nonlocal n_calls
        n_calls += 1
        r = residual_of(values_of(x))
        return np.where(np.isfinite(r), r, 1e3)

    x0 = np.clip([s.to(start[c]) for c, s in zip(cands, scales, strict=True)], 0.0, 1.0)
    r0 = fun(x0)
    res = least_squares(
        fun,
        x0,
        bounds=(np.zeros(len(cands)), np.ones(len(cands))),
        diff_step=2e-3,
        max_nfev=max_nfev or 15 * len(cands),
        x_scale=1.0,
    )
    x, r = (res.x, res.fun) if float(res.fun @ res.fun) <= float(r0 @ r0) else (x0, r0)
    rss = float(r @ r)
    ivs = {}
    if intervals:
        J = np.asarray(res.jac, float)
        n, p = r.size, len(cands)
        s2 = rss / max(n - p, 1) * n / max(effective_n(r), 1.0)
        try:
            cov = s2 * np.linalg.pinv(J.T @ J)
        except np.linalg.LinAlgError:
            cov = np.full((p, p), np.inf)
        for i, (c, s) in enumerate(zip(cands, scales, strict=True)):
            sd = float(np.sqrt(max(cov[i, i], 0.0))) * abs(s.slope(x[i]))
            v = s.back(x[i])
            lo, hi = c.bounds
            ivs[c] = (max(lo, v - 1.96 * sd), min(hi, v + 1.96 * sd)) if np.isfinite(sd) else (lo, hi)
    return JointFit(
        values_of(x), rss, r, ivs, f"least_squares: {res.message} ({n_calls} evaluations)", n_calls
    )
