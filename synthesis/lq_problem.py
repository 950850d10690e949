"""The single-plant delayed-output design: the exact quadratic cost (8) minimised by IPOPT.

The cost of eq (8) from the initial condition of eq (9) is ``J(K) = z0' P z0`` with
``P = Acl' P Acl + Q_z + S' K' R K S`` (a discrete Lyapunov equation of the closed loop with
its delay line), exact for any stable ``Acl``; its gradient and Hessian come from the adjoint
Stein equations (:mod:`servosynth.synthesis.lyapunov`), so IPOPT takes Newton steps on the exact
cost. The literal cost has a degenerate minimum with an integrator mode that ``z0`` never excites
drifting to the unit circle, so the closed-loop spectral radius is constrained to
``max_spectral_radius`` (:mod:`servosynth.synthesis.spectral_radius`). Starts come from a
continuation on that bound scaled from the plant (:mod:`servosynth.synthesis.starts`).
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
from servosynth.synthesis.nlp import GainNLP
from servosynth.synthesis.spectral_radius import DiscBlock, disc_constraints
from servosynth.synthesis.starts import stabilizing_starts

__all__ = ["DelayedOutputProblem", "DelayedOutputResult", "InitialCondition"]

InitialCondition = Literal["literal", "relaxed"]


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
        ``"relaxed"``: the plant at rest with y = 1 (:func:`~servosynth.plants.linear.rest_state`),
        delay line at 1.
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
        from servosynth.synthesis.ipopt import IpoptDriver  # CasADi only where a solve happens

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
