"""Describing functions of single nonlinear elements: Coulomb friction in the forward path, saturation,
relay, backlash.

Coulomb friction follows Kim's eqs (13)-(16) with the corrections the package docstring lists
(:mod:`servosynth.synthesis.describing_function`); the generic elements match python-control's
conventions.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.optimize import brentq

LAMBDA_STAR = 2.0 / np.sqrt(np.pi**2 + 4.0)
"""``F/M`` above which the inertia sticks part of each cycle (``tan(asin lam) = 2/pi``)."""


# --------------------------------------------------------------------------- Coulomb friction


def coulomb_df_of_lambda(lam: float) -> complex:
    """The Coulomb describing function ``N`` at ``lam = F/M`` (a scalar; 1 at 0, 0 from 1 on)."""
    if lam <= 0.0:
        return 1.0 + 0.0j
    if lam >= 1.0:
        return 0.0j
    if lam < LAMBDA_STAR:
        a = 1.0 - 2.0 * lam**2
        b = 2.0 * lam * np.sqrt((2.0 / np.pi) ** 2 - lam**2)
        return complex(a, b)
    al = np.arcsin(lam)
    sa, ca = np.sin(al), np.cos(al)

    # The slide that starts at breakaway (phase al) stops at phase pi + be; eq (16) third line.
    def h(be):
        return np.cos(be) - be * sa + ca - (np.pi - al) * sa

    be = brentq(h, -al, al, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    sb, cb = np.sin(be), np.cos(be)
    a = (np.pi - (al - be) - sa * (ca + cb) - cb * (sa + sb)) / np.pi
    b = (sa + sb) ** 2 / np.pi
    return complex(a, b)


def coulomb_df(M_over_F):
    """Describing function of Coulomb friction in the forward path, eqs (13)-(16) corrected.

    Parameters
    ----------
    M_over_F : float or array_like
        Amplitude ``M`` of the applied torque divided by the friction level ``F`` (``1/lam``).

    Returns
    -------
    complex or ndarray of complex
        ``N = a + j b``; 0 for ``M <= F`` (the inertia never breaks away), 1 for ``M -> inf``.
    """
    x = np.asarray(M_over_F, float)
    out = np.array([coulomb_df_of_lambda(1.0 / v if v > 0 else np.inf) for v in x.ravel()], complex)
    return complex(out[0]) if x.ndim == 0 else out.reshape(x.shape)


def coulomb_df_time_domain(M_over_F: float, n_periods: int = 12) -> complex:
    """Harmonic fit of the exact periodic response of a unit inertia with Coulomb friction.

    Independent of eqs (15)-(16): drives ``v' = sin(theta) - lam sign(v)`` (stuck while
    ``v = 0`` and ``|sin theta| <= lam``) from rest, locates every stop and breakaway by root
    finding on the closed-form velocity, and integrates the fundamental Fourier coefficients of
    the accelerating torque exactly over the last period.

    Parameters
    ----------
    M_over_F : float
        ``M/F = 1/lam``.
    n_periods : int
        Periods simulated; the last is analysed (the transient from rest dies within a few).

    Returns
    -------
    complex
        ``b1 + j a1`` of the accelerating torque per unit ``M`` (``sin`` and ``cos`` coefficients).
    """
    lam = 1.0 / M_over_F
    if lam >= 1.0:
        return 0.0j
    end = 2 * np.pi * n_periods
    start_fit = end - 2 * np.pi
    pieces = []  # (theta0, theta1, direction): sliding with v' = sin - direction*lam
    theta, stuck = 0.0, True
    grid_step = 2 * np.pi / 400
    while theta < end:
        if stuck:
            # breakaway: first theta > current with |sin| > lam
            t = theta
            while abs(np.sin(t)) <= lam:
                t += grid_step
            lo = t - grid_step
            theta = brentq(lambda s: abs(np.sin(s)) - lam, max(lo, theta), t, xtol=1e-14)
            theta = float(np.nextafter(theta, np.inf))
            stuck = False
            continue
        d = float(np.sign(np.sin(theta)))
        t0 = theta

        def vel(s, t0=t0, d=d):
            return d * ((np.cos(t0) - np.cos(s)) - d * lam * (s - t0))

        t = t0 + grid_step
        while vel(t) > 0:
            t += grid_step
        t1 = brentq(vel, max(t - grid_step, t0 + 1e-12), t, xtol=1e-14)
        pieces.append((t0, t1, d))
        theta = t1
        stuck = abs(np.sin(theta)) <= lam
        if not stuck:
            theta = float(np.nextafter(theta, np.inf))

    def prim_sin(s, d):  # integral of (sin s - d lam) sin s
        return s / 2 - np.sin(2 * s) / 4 + d * lam * np.cos(s)

    def prim_cos(s, d):  # integral of (sin s - d lam) cos s
        return np.sin(s) ** 2 / 2 - d * lam * np.sin(s)

    b1 = a1 = 0.0
    for t0, t1, d in pieces:
        lo, hi = max(t0, start_fit), min(t1, end)
        if hi > lo:
            b1 += prim_sin(hi, d) - prim_sin(lo, d)
            a1 += prim_cos(hi, d) - prim_cos(lo, d)
    return complex(b1 / np.pi, a1 / np.pi)


@lru_cache(maxsize=1)
def coulomb_df_locus():
    """The ``-1/N`` locus tabulated densely over ``lam`` in (0, 1): ``(lam, phase, log radius)``, the
    phase in rad within (pi/2, pi) and single-valued along the locus."""
    lam = np.concatenate([np.linspace(1e-4, 0.9, 1500), 1.0 - np.geomspace(0.1, 1e-7, 1500)[1:]])
    N = np.array([coulomb_df_of_lambda(v) for v in lam])
    w = -1.0 / N
    return lam, np.angle(w), np.log(np.abs(w))


def saturation_df(A, limit: float, slope: float = 1.0):
    """Describing function of a symmetric saturation ``clip(slope x, -limit, limit)``.

    Parameters
    ----------
    A : float or array_like
        Input amplitude(s).
    limit : float
        Output bound.
    slope : float
        Gain in the linear region.
    """
    A = np.asarray(A, float)
    r = np.clip(limit / (slope * np.where(A > 0, A, np.inf)), 0.0, 1.0)
    N = slope * (2.0 / np.pi) * (np.arcsin(r) + r * np.sqrt(1.0 - r**2))
    return N[()] if N.ndim == 0 else N


def relay_df(A, level: float, hysteresis: float = 0.0):
    """Describing function of a relay ``+-level`` switching at ``+-hysteresis`` (ideal for 0).

    Returns NaN for ``A < hysteresis`` (the relay never switches). The lag ``-j 4 level c /(pi A^2)``
    is the hysteresis; conventions match ``control.relay_hysteresis_nonlinearity(level, hysteresis)``.
    """
    A = np.asarray(A, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = hysteresis / A
        N = 4.0 * level / (np.pi * A) * (np.sqrt(1.0 - c**2) - 1j * c)
    N = np.where(A >= hysteresis, N, np.nan + 0j)
    return N[()] if N.ndim == 0 else N


def backlash_df(A, width: float):
    """Describing function of friction-dominated backlash of total ``width`` (dead band ``+-width/2``).

    0 for ``A <= width/2``. Conventions match ``control.friction_backlash_nonlinearity(width)``.
    """
    A = np.asarray(A, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.clip(1.0 - width / A, -1.0, 1.0)
        re = 0.5 + (np.arcsin(q) + q * np.sqrt(1.0 - q**2)) / np.pi
        im = -(2.0 * width / A - (width / A) ** 2) / np.pi
        N = re + 1j * im
    N = np.where(A > width / 2, N, 0j)
    return N[()] if N.ndim == 0 else N
