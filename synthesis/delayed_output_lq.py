"""Optimal delayed-output gains: minimise the quadratic cost (8) exactly, as an IPOPT NLP.

The cost of eq (8) from the initial condition of eq (9) is ``J(K) = z0' P z0`` with
``P = Acl' P Acl + Q_z + S' K' R K S`` (a discrete Lyapunov equation of the closed loop with
its delay line), exact for any stable ``Acl``; its gradient and Hessian come from the adjoint
Stein equations (:mod:`servosynth.synthesis.lyapunov`), so IPOPT takes Newton steps on the exact
cost. The literal cost has a degenerate minimum with an integrator mode that ``z0`` never excites
drifting to the unit circle, so the closed-loop spectral radius is constrained to
``max_spectral_radius``. Starts come from a continuation on that bound scaled from the plant
(:mod:`servosynth.synthesis.starts`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

from servosynth.plants.linear import LinearPlant, as_plant, rest_state
from servosynth.synthesis.delayed_output import (
    AugmentedLoop,
    DelayedOutputController,
    DelayedOutputStructure,
    augment,
)
from servosynth.synthesis.lyapunov import CostBlock, QuadraticCost
from servosynth.synthesis.nlp import GainNLP, IpoptDriver, fd_row_hessians
from servosynth.synthesis.starts import NoStabilizingGains, stabilizing_starts

__all__ = [
    "DelayedOutputProblem",
    "DelayedOutputResult",
    "DiscBlock",
    "NoStabilizingGains",
    "default_max_spectral_radius",
    "disc_constraints",
    "rest_state",
    "stabilizing_starts",
]

InitialCondition = Literal["literal", "relaxed"]


def default_max_spectral_radius(T: float, settling_time: float | None) -> tuple[float, str]:
    """The bound and why: a mode with |λ| above ``exp(-4T/Ts)`` cannot decay into a 2 % band
    within the settling time ``Ts`` once a disturbance excites it; without ``Ts``, 0.99."""
    if settling_time:
        return float(np.exp(-4.0 * T / settling_time)), (
            f"exp(-4T/Ts) with Ts = {settling_time:g} s: the slowest mode's envelope e^(-t/tau) "
            "reaches 2 % (4 tau) within the settling time"
        )
    return 0.99, "default 0.99 (no settling-time requirement given)"


@dataclass(frozen=True)
class DelayedOutputResult:
    """Outcome of :meth:`DelayedOutputProblem.solve`; fitted values end in ``_`` nowhere: frozen."""

    controller: DelayedOutputController
    cost: float
    spectral_radius: float
    max_spectral_radius: float
    constraint_active: bool
    status: str
    success: bool
    iterations: int
    gradient_norm: float
    lagrangian_gradient_norm: float
    wall_time_s: float
    initial_condition: str
    n_starts: int
    n_converged: int
    starts: tuple[dict, ...] = field(default=(), repr=False)

    @property
    def gains(self) -> dict[str, float]:
        return self.controller.gains_dict()


def leading_modes(loop: AugmentedLoop, K: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``q`` largest squared eigenvalue moduli of ``Acl(K)``, one per real mode or conjugate
    pair, and their exact gradients ``d|λ|²/dK`` from first-order perturbation
    ``dλ = wᵀ dA v / (wᵀ v)``."""
    return _leading_modes(loop, _eig(loop.closed_loop(K)), q)


def _eig(Acl):
    """Eigenvalues with right and left eigenvectors from one LAPACK call."""
    from scipy.linalg import eig

    lam, vl, vr = eig(Acl, left=True, right=True, check_finite=False)
    return lam, vr, vl.conj()  # w' A = lam w' with w = conj(vl)


def _leading_modes(loop, eigs, q):
    lam, V, W = eigs
    keep = [i for i in range(lam.size) if lam[i].imag >= -1e-12 * max(1.0, abs(lam[i]))]
    keep.sort(key=lambda i: -abs(lam[i]))
    keep = keep[:q]
    vals = np.zeros(q)
    grads = np.zeros((q, loop.S.shape[0]))
    for r, i in enumerate(keep):
        v, w = V[:, i], W[:, i]
        dlam = -(w @ loop.Bu) * (loop.S @ v) / (w @ v)  # dAcl/dK_j = -Bu S_j
        vals[r] = abs(lam[i]) ** 2
        grads[r] = 2.0 * np.real(np.conj(lam[i]) * dlam)
    return vals, grads


def disc_constraints(loop: AugmentedLoop, K: np.ndarray, rmax: float, q: int):
    """Smooth constraints ``g(K) <= 0`` that hold iff every eigenvalue has modulus <= rmax.

    The optimum of the degenerate literal cost puts two real closed-loop eigenvalues together on
    the bound, where each eigenvalue alone is not differentiable (a Jordan block). Their sum ``s``
    and product ``p`` are: they come from the leading invariant subspace of an ordered real Schur
    form. Both roots of ``z² − s z + p`` lie in the closed disc of radius r iff (Jury)
    ``p <= r²``, ``r² − s r + p >= 0`` and ``r² + s r + p >= 0``. The next ``q`` modes, simple
    there, get one modulus constraint each. Returns ``(g, dg/dK)``.
    """
    from scipy.linalg import schur

    Acl = loop.closed_loop(K)
    eigs = _eig(Acl)
    lam = eigs[0]
    mods = np.sort(np.abs(lam))[::-1]
    top = lam[np.argmax(np.abs(lam))]
    # cluster: a complex pair, two leading reals, or a lone leading real
    if abs(top.imag) > 1e-12 or (mods.size > 1 and _next_is_real(lam, top)):
        k = 2
    else:
        k = 1
    thresh = 0.5 * (mods[k - 1] + mods[k]) if mods.size > k else 0.0
    T, Z, sdim = schur(Acl, output="real", sort=lambda re, im: np.hypot(re, im) > thresh)
    if sdim != k:  # a tie with the next mode: fall back to the plain modulus of the leading mode
        k = 1
        T, Z, sdim = schur(Acl, output="real", sort=lambda re, im: np.hypot(re, im) >= mods[0] * (1 - 1e-9))
        k = sdim
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    Y = _sylvester_quasi_triangular(T11, T22, T12) if T22.size else np.zeros((k, 0))
    Wt = np.hstack([np.eye(k), Y]) @ Z.T  # left invariant basis, Wt @ V = I
    V = Z[:, :k]
    a = Wt @ loop.Bu
    B = loop.S @ V  # row j: S_j V
    p_gain = loop.S.shape[0]
    if k == 2:
        s, pr = np.trace(T11), np.linalg.det(T11)
        adj = np.array([[T11[1, 1], -T11[0, 1]], [-T11[1, 0], T11[0, 0]]])
        ds = -(B @ a)
        dp = -np.einsum("jk,kl,l->j", B, adj, a)
    else:
        lam1 = T11[0, 0]
        s, pr = 2.0 * lam1, lam1**2
        dl = -(B[:, 0] * a[0])
        ds, dp = 2.0 * dl, 2.0 * lam1 * dl
    r = rmax
    g = [pr - r * r, -(r * r - s * r + pr), -(r * r + s * r + pr)]
    dg = [dp, -(-ds * r + dp), -(ds * r + dp)]
    # remaining modes (outside the cluster), one modulus constraint each
    vals, grads = _leading_modes(loop, eigs, q + 2)
    n_cluster_modes = 1  # the cluster is one entry of leading_modes (a pair or one real) ...
    if k == 2 and abs(top.imag) <= 1e-12:
        n_cluster_modes = 2  # ... or two real modes
    g += list(vals[n_cluster_modes : n_cluster_modes + q] - r * r)
    dg += list(grads[n_cluster_modes : n_cluster_modes + q])
    g = np.asarray(g)
    dg = np.asarray(dg).reshape(len(g), p_gain)
    return g, dg


def _sylvester_quasi_triangular(T11, T22, T12):
    """``Y`` with ``T11 Y - Y T22 = T12`` for blocks of a real Schur form (LAPACK trsyl, no
    re-factorisation: both are already quasi-triangular)."""
    from scipy.linalg import lapack

    Y, scale, info = lapack.dtrsyl(T11, T22, T12, isgn=-1)
    if info < 0:
        raise np.linalg.LinAlgError(f"trsyl failed (info {info})")
    return Y / scale


def _next_is_real(lam: np.ndarray, top: complex) -> bool:
    rest = list(lam)
    rest.remove(top)
    return abs(max(rest, key=abs).imag) <= 1e-12


def spectral_radius_sq_gradient(loop: AugmentedLoop, K: np.ndarray) -> np.ndarray:
    return leading_modes(loop, K, 1)[1][0]


class DiscBlock:
    """:func:`disc_constraints` as a constraint block (``g <= 0``) of
    :class:`servosynth.synthesis.nlp.GainNLP`.

    By default the rows enter IPOPT's Newton model without their curvature: measured on the three
    bundled delayed-output examples (bound active on the DC motor and the two-mass drive), adding
    it by differences of the exact Jacobian (``curvature=True``) took 2-5 times as long and saved
    no iterations.
    """

    def __init__(
        self, loop: AugmentedLoop, rmax: float, q: int, name: str = "spectral_radius", curvature: bool = False
    ):
        self.loop, self.rmax, self.q, self.name = loop, float(rmax), q, name
        if curvature:
            self.row_hessians = self._row_hessians
        self.size = 3 + q
        self.lower = np.full(self.size, -np.inf)
        self.upper = np.zeros(self.size)
        self._key, self._val = None, None

    def _at(self, K):
        K = np.asarray(K, float)
        key = K.tobytes()
        if key != self._key:
            self._key, self._val = key, disc_constraints(self.loop, K, self.rmax, self.q)
        return self._val

    def value(self, K):
        return self._at(K)[0]

    def jacobian(self, K):
        return self._at(K)[1]

    def _row_hessians(self, K):
        return fd_row_hessians(lambda k: disc_constraints(self.loop, k, self.rmax, self.q)[1], K)

    def hessian(self, K, lam):
        p = np.asarray(K).size
        if not hasattr(self, "row_hessians"):
            return np.zeros((p, p))
        return np.einsum("i,ijk->jk", lam, self.row_hessians(K))


@dataclass(frozen=True)
class DelayedOutputProblem:
    """The design problem as data (cvxpy-style): build it, then call :meth:`solve`.

    Parameters
    ----------
    plant : LinearPlant
        Continuous SISO plant; friction and disturbance are ignored for the design (eq (4)).
    structure : DelayedOutputStructure
        Sample time, delays and integrators.
    Q : ndarray, shape (n + m, n + m)
        Weight on ``x_hat = (x, xi)`` of eq (8); PSD.
    R : float
        Weight on ``u^2``.
    initial_condition : {"literal", "relaxed"}
        ``"literal"``: eq (9), y = 1 and every other state 0 (spring stretched), delay line at 1.
        ``"relaxed"``: the plant at rest with y = 1 (:func:`rest_state`), delay line at 1.
    max_spectral_radius : float
        Closed-loop spectral radius bound, in (0, 1).
    """

    plant: LinearPlant
    structure: DelayedOutputStructure
    Q: np.ndarray
    R: float = 1.0
    initial_condition: InitialCondition = "literal"
    max_spectral_radius: float = 0.99

    def __post_init__(self):
        object.__setattr__(self, "plant", as_plant(self.plant))
        n, m = self.plant.n_states, self.structure.n_integrators
        Q = np.asarray(self.Q, float)
        if Q.shape != (n + m, n + m):
            raise ValueError(f"Q must be {n + m}x{n + m} for {n} plant states and {m} integrators")
        object.__setattr__(self, "Q", Q)

    # -- derived data ------------------------------------------------------------------
    @cached_property  # the ZOH and augmentation once per problem, not once per cost evaluation
    def loop(self) -> AugmentedLoop:
        Phi, Gamma = self.plant.discretize(self.structure.T)
        return augment(Phi, Gamma, self.plant.C, self.structure)

    def z0(self) -> np.ndarray:
        s = self.structure
        n, m = self.plant.n_states, s.n_integrators
        if self.initial_condition == "literal":
            x0 = np.zeros(n)
            x0[int(np.argmax(np.abs(self.plant.C.ravel())))] = 1.0 / self.plant.C.ravel().max()
        else:
            x0 = rest_state(self.plant, 1.0)
        return np.concatenate([x0, np.zeros(m), np.full(s.buffer_length, 1.0)])

    def weights(self, loop: AugmentedLoop) -> np.ndarray:
        return loop.E.T @ self.Q @ loop.E

    @cached_property
    def quadratic_cost(self) -> QuadraticCost:
        """The cost (8) as a :class:`~servosynth.synthesis.lyapunov.QuadraticCost` of the gains."""
        loop, z0 = self.loop, self.z0()
        return QuadraticCost(loop.A0, loop.Bu, loop.S, self.weights(loop), self.R, np.outer(z0, z0))

    def cost(self, K) -> float:
        """Exact J of eq (8) by a discrete Lyapunov (Stein) solve; ``inf`` for an unstable loop."""
        return self.quadratic_cost.value(K)

    def is_stabilizable(self, tol: float = 1e-9) -> tuple[bool, list[complex]]:
        """PBH test of the augmented loop for modes with |λ| >= 1 not reachable from u."""
        loop = self.loop
        lam = np.linalg.eigvals(loop.A0)
        bad = []
        N = loop.A0.shape[0]
        for mu in lam:
            if abs(mu) >= 1.0 - 1e-12:
                M = np.hstack([loop.A0 - mu * np.eye(N), loop.Bu[:, None]])
                if np.linalg.matrix_rank(M, tol=tol * max(1.0, np.abs(M).max())) < N:
                    bad.append(complex(mu))
        return (not bad), bad

    # -- NLP ---------------------------------------------------------------------------
    def solve(
        self,
        *,
        n_starts: int = 8,
        seed: int = 0,
        initial_gains=None,
        max_iter: int = 500,
        tol: float = 1e-10,
        n_modes: int = 4,
    ) -> DelayedOutputResult:
        """Multi-start IPOPT with the exact gradient and Hessian of J; the best converged local minimum.

        Starts: ``initial_gains`` (if inside the bound) and points from
        :func:`~servosynth.synthesis.starts.stabilizing_starts`. One solver serves every start.

        Raises
        ------
        ValueError
            The augmented plant is not stabilisable.
        NoStabilizingGains
            (a ``ValueError``) the start search reached no gains inside the bound; its message says
            how close it came and what to change.
        RuntimeError
            Every IPOPT start failed.
        """
        t0 = time.perf_counter()
        loop = self.loop
        ok, bad = self.is_stabilizable()
        if not ok:
            raise ValueError(f"augmented plant is not stabilisable: uncontrollable modes {bad}")
        q = min(n_modes, loop.A0.shape[0] - 2)
        rmax = self.max_spectral_radius
        cost = self.quadratic_cost
        starts = stabilizing_starts(loop, n_starts, rmax, seed=seed, initial=initial_gains, cost=cost)
        # J unscaled: dividing it by its start value made IPOPT's monotone barrier take 2-3x the
        # iterations on the bundled examples, for the same optimum
        scale = 1.0
        block, disc = CostBlock(cost, scale), DiscBlock(loop, rmax, q)
        nlp = GainNLP(self.structure.n_gains, [block], [disc])
        driver = IpoptDriver(nlp, {"max_iter": max_iter, "tol": tol, "acceptable_iter": 0})
        runs = []
        for k0 in starts:
            try:
                run = driver.solve(k0, lbg=nlp.lbg, ubg=nlp.ubg)  # every mode inside the disc
            except RuntimeError as exc:  # IPOPT evaluation failure: record and go on
                runs.append({"start": k0.tolist(), "status": f"error: {exc}", "success": False})
                continue
            k = run.x
            rho = loop.spectral_radius(k)
            runs.append(
                {
                    "start": k0.tolist(),
                    "gains": k.tolist(),
                    "cost": float(cost.value(k)),
                    "spectral_radius": rho,
                    "status": run.status,
                    "success": run.success and rho <= rmax * (1 + 1e-6),
                    "iterations": run.iterations,
                    "lam_g": (run.lam_g * scale).tolist(),  # multipliers of J itself
                }
            )
        good = [r for r in runs if r["success"]]
        pool = good or [r for r in runs if "cost" in r]
        if not pool:
            raise RuntimeError("every IPOPT start failed: " + "; ".join(r["status"] for r in runs))
        best = min(pool, key=lambda r: r["cost"] if np.isfinite(r["cost"]) else np.inf)
        kb = np.asarray(best["gains"])
        gJ = cost.at(kb).gradient
        active = best["spectral_radius"] >= rmax * (1 - 1e-6)
        gL = gJ + np.asarray(best["lam_g"]) @ disc_constraints(loop, kb, rmax, q)[1]
        return DelayedOutputResult(
            controller=DelayedOutputController(self.structure, kb),
            cost=float(best["cost"]),
            spectral_radius=best["spectral_radius"],
            max_spectral_radius=rmax,
            constraint_active=bool(active),
            status=best["status"],
            success=bool(best["success"]),
            iterations=best["iterations"],
            gradient_norm=float(np.linalg.norm(gJ)),
            lagrangian_gradient_norm=float(np.linalg.norm(gL)),
            wall_time_s=time.perf_counter() - t0,
            initial_condition=self.initial_condition,
            n_starts=len(runs),
            n_converged=len(good),
            starts=tuple(runs),
        )
