"""Stabilising start gains for a delayed-output loop, scaled from the plant itself.

The Lyapunov cost is finite only for a stable closed loop, so every local optimisation of it must
start from gains whose spectral radius is below the bound. They are found by a continuation on the
spectral-radius bound: with the closed loop divided by ``alpha``, the cost ``J_alpha(K)`` of a
balanced excitation and weight is finite exactly when every eigenvalue has modulus below ``alpha``,
so minimising it from a point with ``rho(K) < alpha`` keeps ``rho < alpha`` and pushes the
eigenvalues inwards; ``alpha`` then shrinks towards the radius reached, stage by stage, until the
bound is met. The state and input weights come from a diagonal balancing of the open loop
(``scipy.linalg.matrix_balance``), so neither the units of the plant nor the size of its gains
(volts per radian or per micro-radian) matter. A failure is a search result, not a proof:
:class:`NoStabilizingGains` says what was reached and what to change.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import matrix_balance

from servosynth.synthesis.delayed_output import AugmentedLoop
from servosynth.synthesis.lyapunov import CostBlock, QuadraticCost
from servosynth.synthesis.nlp import GainNLP


class NoStabilizingGains(ValueError):
    """The start search found no gains below the spectral-radius bound (a search result).

    Attributes
    ----------
    bound, best_radius : float
        The bound asked for and the smallest spectral radius the search reached.
    best_gains : ndarray
        Gains at ``best_radius``.
    """

    def __init__(self, loop: AugmentedLoop, bound: float, best_radius: float, best_gains: np.ndarray):
        self.bound, self.best_radius = float(bound), float(best_radius)
        self.best_gains = np.asarray(best_gains, float)
        s = loop.structure
        names = s.gain_names
        k = ", ".join(f"{n} = {v:.4g}" for n, v in zip(names, self.best_gains, strict=True))
        hints = [f"more delayed samples (n_delays > {s.n_delays})", f"another basic delay (h = {s.h})"]
        if best_radius < 1.0:
            ts = -4.0 * s.T / np.log(min(best_radius * 1.001, 0.999999))
            hints.append(
                f"a slower bound: max_spectral_radius above {best_radius:.4g} (settling time >= {ts:.3g} s)"
            )
        super().__init__(
            f"found no gains with spectral radius below {bound:.6g}; best reached {best_radius:.6g} "
            f"with {k}; this is a search result, not a proof. Try " + ", ".join(hints)
        )


def balanced_weights(loop: AugmentedLoop) -> tuple[np.ndarray, np.ndarray, float]:
    """``(Z, W, R)``: identity excitation and state weight in the balanced coordinates of the open
    loop, and the input weight that makes the balanced input column of unit size."""
    _, (d, _) = matrix_balance(loop.A0, permute=False, separate=True)
    d = np.asarray(d, float)
    Z = np.diag(d**2)
    W = np.diag(d**-2.0)
    R = float(np.sum((loop.Bu / d) ** 2)) or 1.0
    return Z, W, R


def reach_spectral_radius(
    loop: AugmentedLoop,
    bound: float,
    K0=None,
    *,
    margin: float = 0.5,
    max_stages: int = 40,
    shrink: float = 0.3,
) -> tuple[np.ndarray, list[float]]:
    """Gains with spectral radius below ``bound - margin (1 - bound)``, by continuation on ``alpha``.

    A start well inside the bound keeps the first interior-point iterations away from it; when the
    radius stalls between that target and the bound, the best gains (inside the bound) are returned.

    Parameters
    ----------
    loop : AugmentedLoop
    bound : float
        Spectral-radius bound to reach.
    K0 : array_like, optional
        Start gains (default 0: the open loop).
    margin : float
        How far inside the bound to aim, as a fraction of ``1 - bound``.
    max_stages : int
        Continuation stages before giving up.
    shrink : float
        ``alpha <- rho + shrink (alpha - rho)`` after each stage.

    Returns
    -------
    K : ndarray
    radii : list of float
        Spectral radius after each stage.

    Raises
    ------
    NoStabilizingGains
        When the radius stops falling above the bound (with the best gains found).
    """
    from servosynth.synthesis.ipopt import IpoptDriver  # CasADi only where a solve happens

    p = loop.S.shape[0]
    K = np.zeros(p) if K0 is None else np.asarray(K0, float).copy()
    target = bound - margin * (1.0 - bound)
    rho = loop.spectral_radius(K)
    radii = [rho]
    if rho < target:
        return K, radii
    Z, W, R = balanced_weights(loop)
    block = CostBlock(QuadraticCost(loop.A0, loop.Bu, loop.S, W, R, Z, 1.0))
    # a stage only has to push the radius down, not converge: a few Newton steps suffice
    drv = IpoptDriver(GainNLP(p, [block]), {"tol": 1e-6, "max_iter": 40, "acceptable_iter": 3})
    alpha = 1.02 * max(rho, 1e-3)
    best_rho, best_K, stalled = rho, K, 0
    for _ in range(max_stages):
        block.cost = QuadraticCost(loop.A0, loop.Bu, loop.S, W, R, Z, alpha)
        block._key = None
        block.scale = block.cost.value(K)
        run = drv.solve(K)
        K_new = run.x
        r_new = loop.spectral_radius(K_new)
        if not np.isfinite(run.f) or r_new >= alpha:  # IPOPT left the domain: keep the last point
            K_new, r_new = K, rho
        K, rho = K_new, r_new
        radii.append(rho)
        if rho < target:
            return K, radii
        # stalled: three stages in a row each gaining less than 0.1 % of the decay margin 1 - rho
        stalled = stalled + 1 if best_rho - rho < 1e-3 * (1.0 - best_rho) else 0
        if rho < best_rho:
            best_rho, best_K = rho, K
        if stalled >= 3:
            break
        alpha = rho + shrink * (alpha - rho)
    if best_rho < bound:
        return best_K, radii
    raise NoStabilizingGains(loop, bound, best_rho, best_K)


def stabilizing_starts(
    loop: AugmentedLoop,
    n: int,
    rmax: float,
    *,
    seed: int = 0,
    initial=None,
    cost: QuadraticCost | None = None,
    spread: float = 0.5,
) -> list[np.ndarray]:
    """``n`` start points strictly inside the spectral-radius bound ``rmax``.

    The first is ``initial`` when it meets the bound, else the continuation of
    :func:`reach_spectral_radius` from it (or from zero gains). The others perturb that centre: in
    the eigenbasis of the cost Hessian (``cost`` given) by steps that raise its quadratic model by
    about ``spread`` times the cost, else by ``spread`` relative to each gain; each is pulled back
    towards the centre until it meets the bound.

    Raises
    ------
    NoStabilizingGains
        When no start below the bound is found (a search result, not a proof).
    """
    rng = np.random.default_rng(seed)
    starts: list[np.ndarray] = []
    if initial is not None:
        initial = np.asarray(initial, float)
        if loop.spectral_radius(initial) < rmax:
            starts.append(initial)
    if not starts:
        try:
            starts.append(reach_spectral_radius(loop, rmax, initial)[0])
        except NoStabilizingGains:
            if initial is None:
                raise
            starts.append(reach_spectral_radius(loop, rmax)[0])
    c = starts[0]
    p = c.size
    M = None
    if cost is not None and n > len(starts):
        pt = cost.at(c)
        if np.isfinite(pt.value):
            lam, V = np.linalg.eigh(pt.hessian)
            lam = np.maximum(np.abs(lam), 1e-8 * np.max(np.abs(lam)))
            M = V / np.sqrt(lam) * np.sqrt(2.0 * spread * pt.value)
    tries = 0
    while len(starts) < n and tries < 50 * n:
        tries += 1
        u = rng.normal(size=p)
        if M is not None:
            step = M @ (u / np.linalg.norm(u))
        else:
            step = spread * u * (np.abs(c) + 1e-3 * max(np.abs(c).max(), 1.0))
        for _ in range(20):
            k = c + step
            if loop.spectral_radius(k) < rmax:
                starts.append(k)
                break
            step = 0.5 * step
    return starts
