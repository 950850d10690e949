"""The plant-set design problem as data, and its solve: multi-start IPOPT, elastic fallback, Pareto front."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal

import numpy as np

from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.synthesis.describing_function import friction_element, predict_limit_cycles
from servosynth.synthesis.lq_problem import DelayedOutputProblem, InitialCondition
from servosynth.synthesis.lyapunov import CostBlock
from servosynth.synthesis.nlp import GainNLP
from servosynth.synthesis.plant_set_design.blocks import (
    BACK_OFF,
    LimitCycleBlock,
    SensitivityBlock,
    StepRowsBlock,
    StepSamples,
)
from servosynth.synthesis.plant_set_design.constraints import DesignConstraints
from servosynth.synthesis.plant_set_design.diagnosis import binding, kkt_norms, verdict
from servosynth.synthesis.plant_set_design.figures import input_loop_margins, step_figures
from servosynth.synthesis.plant_set_design.plant_set import PlantSet
from servosynth.synthesis.plant_set_design.results import (
    ParetoFront,
    ParetoPoint,
    PlantReport,
    PlantSetResult,
    RequirementCheck,
)
from servosynth.synthesis.spectral_radius import DiscBlock
from servosynth.synthesis.starts import stabilizing_starts


@dataclass(frozen=True)
class PlantSetProblem:
    """Delayed-output gains for a set of plants under design constraints, as data; :meth:`solve` it.

    Parameters
    ----------
    plant_set : PlantSet
    structure : DelayedOutputStructure
    Q, R, initial_condition
        The cost (8) of every plant, as :class:`~servosynth.synthesis.lq_problem.DelayedOutputProblem`.
    constraints : DesignConstraints
        The limits imposed at every plant.
    objective : {"worst", "mean"}
        Worst (epigraph) or mean cost over the set.
    """

    plant_set: PlantSet
    structure: DelayedOutputStructure
    Q: np.ndarray
    R: float = 1.0
    initial_condition: InitialCondition = "relaxed"
    constraints: DesignConstraints = DesignConstraints()
    objective: Literal["worst", "mean"] = "worst"

    def __post_init__(self):
        if self.objective not in ("worst", "mean"):
            raise ValueError(f"objective must be 'worst' or 'mean', got {self.objective!r}")
        r = self.constraints
        for name in ("overshoot", "settling_time", "max_limit_cycle_amplitude"):
            v = getattr(r, name)
            if v is not None and not v > 0:
                raise ValueError(f"requirements.{name} must be positive, got {v}")
        if r.max_limit_cycle_amplitude is not None:
            for lab, p in zip(self.plant_set.labels, self.plant_set.plants, strict=True):
                if not p.friction:
                    raise ValueError(f"plant {lab!r}, limit-cycle bound: has no friction element")
                if r.limit_cycle_cut is not None:
                    try:
                        friction_element(p, r.limit_cycle_cut)
                    except ValueError as exc:
                        raise ValueError(f"plant {lab!r}, limit-cycle bound: {exc}") from None

    def cuts(self, plant) -> tuple[str, ...]:
        """The friction elements whose predicted limit cycle is bounded: ``limit_cycle_cut``, else
        every element of ``plant`` (none where the plant lacks the named one)."""
        cut = self.constraints.limit_cycle_cut
        if cut is None:
            return tuple(fe.name for fe in plant.friction)
        try:
            return (friction_element(plant, cut).name,)
        except ValueError:
            return ()

    @property
    def rmax(self) -> float:
        return self.constraints.spectral_radius_bound(self.structure.T)[0]

    @cached_property
    def members(self) -> tuple[DelayedOutputProblem, ...]:
        """One single-plant problem per plant (its loop, cost and spectral-radius bound)."""
        return tuple(
            DelayedOutputProblem(p, self.structure, self.Q, self.R, self.initial_condition, self.rmax)
            for p in self.plant_set.plants
        )

    @cached_property
    def _responses(self) -> tuple[StepSamples, ...]:
        n = int(math.ceil(self.constraints.horizon_s() / self.structure.T))
        return tuple(StepSamples(m.loop, n) for m in self.members)

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self, K) -> tuple[PlantReport, ...]:
        """Every plant's cost, spectral radius, requirement checks and predicted limit cycle at ``K``."""
        K = np.asarray(K, float)
        r, T = self.constraints, self.structure.T
        rmax = self.rmax
        n_long = int(math.ceil(max(30.0, r.horizon_s()) / T)) + 1
        reports = []
        c = DelayedOutputController(self.structure, K)
        for lab, par, m in zip(self.plant_set.labels, self.plant_set.parameters, self.members, strict=True):
            rho = m.loop.spectral_radius(K)
            checks = {"spectral_radius": RequirementCheck(rho, rmax, bool(rho <= rmax))}
            if rho < 1.0:
                os_, ts = step_figures(m.loop.step_response(K, n_long), T, r.settling_band)
            else:
                os_, ts = math.inf, math.inf
            if r.overshoot is not None:
                checks["overshoot"] = RequirementCheck(os_, r.overshoot, bool(os_ <= r.overshoot))
            if r.settling_time is not None:
                checks["settling_time"] = RequirementCheck(ts, r.settling_time, bool(ts <= r.settling_time))
            lc = None
            cuts = self.cuts(m.plant)
            if rho < 1.0 and cuts:
                stable = [p for cut in cuts for p in predict_limit_cycles(m.plant, c, cut=cut) if p.stable]
                worst = max(stable, key=lambda p: p.M1, default=None)
                M1 = 0.0 if worst is None else worst.M1
                if worst is not None:
                    lc = {"omega": worst.omega, "M1": worst.M1, "element": worst.element}
                if r.max_limit_cycle_amplitude is not None:
                    lim = r.max_limit_cycle_amplitude
                    checks["predicted_limit_cycle_amplitude"] = RequirementCheck(M1, lim, bool(M1 <= lim))
            elif r.max_limit_cycle_amplitude is not None:
                checks["predicted_limit_cycle_amplitude"] = RequirementCheck(
                    math.inf, r.max_limit_cycle_amplitude, False
                )
            margins = input_loop_margins(m.loop, K, T) if rho < 1.0 else {}
            ms = margins.get("sensitivity_peak", math.inf)
            if r.max_sensitivity is not None:
                checks["max_sensitivity"] = RequirementCheck(
                    ms, r.max_sensitivity, bool(ms <= r.max_sensitivity)
                )
            if r.min_gain_margin_db is not None:  # a lower limit: checked as -GM <= -limit
                gm = margins.get("gain_margin_db", -math.inf)
                checks["min_gain_margin_db"] = RequirementCheck(
                    gm, r.min_gain_margin_db, bool(gm >= r.min_gain_margin_db), "min"
                )
            if r.min_phase_margin_deg is not None:
                pm = margins.get("phase_margin_deg", -math.inf)
                checks["min_phase_margin_deg"] = RequirementCheck(
                    pm, r.min_phase_margin_deg, bool(pm >= r.min_phase_margin_deg), "min"
                )
            reports.append(PlantReport(lab, dict(par), m.cost(K), rho, checks, lc, margins))
        return tuple(reports)

    # -- the NLP -------------------------------------------------------------------------------
    def _constraint_blocks(self, *, limit_cycle: bool = True) -> list:
        r, T = self.constraints, self.structure.T
        blocks = []
        q = min(4, self.members[0].loop.A0.shape[0] - 2)
        for lab, m, resp in zip(self.plant_set.labels, self.members, self._responses, strict=True):
            blocks.append(_tag(DiscBlock(m.loop, self.rmax * (1 - BACK_OFF), q), "spectral_radius", lab))
            k = np.arange(1, resp.n + 1)
            ks = math.floor(r.settling_time / T + 1e-9) if r.settling_time is not None else resp.n + 1
            if r.overshoot is not None:
                # after the settling time the band rows bound the overshoot too, unless it is tighter
                tighter = r.settling_time is None or r.overshoot < r.settling_band
                rows = np.arange(resp.n) if tighter else np.flatnonzero(k < ks)
                up = 1.0 + r.overshoot * (1 - BACK_OFF)
                blk = StepRowsBlock(resp, rows, -np.inf, up, "overshoot", r.overshoot)
                blocks.append(_tag(blk, "overshoot", lab))
            if r.settling_time is not None:
                rows = np.flatnonzero(k >= ks)
                bnd = r.settling_band * (1 - BACK_OFF)
                blk = StepRowsBlock(resp, rows, 1.0 - bnd, 1.0 + bnd, "settling_time", r.settling_band)
                blocks.append(_tag(blk, "settling_time", lab))
            if limit_cycle and r.max_limit_cycle_amplitude is not None:
                for cut in self.cuts(m.plant):  # one row per element: each smooth, the worst binds
                    blk = LimitCycleBlock(m.plant, self.structure, r.max_limit_cycle_amplitude, cut)
                    blocks.append(_tag(blk, "predicted_limit_cycle_amplitude", lab))
            if r.sensitivity_bound() is not None:  # named by the requirement that sets the bound
                blk = SensitivityBlock(m.loop, T, r.sensitivity_bound())
                blocks.append(_tag(blk, "sensitivity_peak", lab))
        return blocks

    def _starts(self, n_starts, seed, initial_gains) -> list[np.ndarray]:
        """Stable at every plant: ``initial_gains``, the nominal single-plant optimum (a warm start
        from the related problem), then perturbations of it."""
        ok = [m.loop for m in self.members]

        def stable_everywhere(k):
            return all(lp.spectral_radius(k) < 1.0 for lp in ok)

        starts = []
        if initial_gains is not None and stable_everywhere(np.asarray(initial_gains, float)):
            starts.append(np.asarray(initial_gains, float))
        nom = self.members[self.plant_set.nominal]
        if len(starts) < n_starts:
            single = nom.solve(n_starts=1, seed=seed, initial_gains=initial_gains)
            if stable_everywhere(single.controller.gains):
                starts.append(single.controller.gains)
        if len(starts) < n_starts:
            centre = starts[0] if starts else None
            more = stabilizing_starts(
                nom.loop, n_starts + 4, self.rmax, seed=seed, initial=centre, cost=nom.quadratic_cost
            )
            starts += [k for k in more[1:] if stable_everywhere(k)][: n_starts - len(starts)]
        if not starts:
            raise ValueError("found no start gains that keep every plant of the set stable")
        return starts

    def _run(self, costs, constraints, objective, starts, *, max_iter, tol, elastic=False):
        from servosynth.synthesis.ipopt import IpoptDriver  # CasADi only where a solve happens

        nlp = GainNLP(
            self.structure.n_gains,
            costs,
            constraints,
            objective=objective,
            weights=np.full(len(costs), 1.0 / len(costs)),
            elastic=elastic,
        )
        opts = {"max_iter": max_iter, "tol": tol, "acceptable_iter": 0, "mu_strategy": "adaptive"}
        driver = IpoptDriver(nlp, opts)
        runs = []
        for k0 in starts:
            x0 = np.zeros(nlp.n_x)
            x0[: nlp.p] = k0
            if nlp.epigraph:
                x0[nlp.p] = np.max(nlp.cost_values(k0)) * (1 + 1e-3)
            if elastic:
                viol = []
                for b in nlp.soft_blocks:
                    v = np.asarray(b.value(k0), float)
                    over = np.maximum(v - b.upper, b.lower - v)
                    viol.append(max(0.0, float(np.max(over, initial=0.0))) / b.slack_scale + 1e-3)
                x0[nlp.n_x - nlp.n_s :] = viol
            try:
                run = driver.solve(x0, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
            except RuntimeError as exc:
                runs.append((k0, None, f"error: {exc}"))
                continue
            runs.append((k0, run, run.status))
        return nlp, runs

    def solve(
        self,
        *,
        n_starts: int = 3,
        seed: int = 0,
        initial_gains=None,
        max_iter: int = 300,
        tol: float = 1e-8,
        max_limit_cycle_amplitude: float | None = None,
    ) -> PlantSetResult:
        """Multi-start IPOPT; the best design that meets every requirement, else the best compromise.

        Parameters
        ----------
        n_starts : int
            Starts: ``initial_gains``, the nominal single-plant optimum, perturbations of it.
        max_limit_cycle_amplitude : float, optional
            Overrides ``constraints.max_limit_cycle_amplitude`` (the Pareto sweep's bound).
        """
        t0 = time.perf_counter()
        prob = self
        if max_limit_cycle_amplitude is not None:
            prob = replace(
                self,
                constraints=replace(self.constraints, max_limit_cycle_amplitude=max_limit_cycle_amplitude),
            )
            prob.__dict__["members"] = self.members  # same plants: share the loops and caches
            prob.__dict__["_responses"] = self._responses
        starts = prob._starts(n_starts, seed, initial_gains)
        scale = max(self.members[self.plant_set.nominal].cost(starts[0]), 1e-12)
        costs = [
            _tag(CostBlock(m.quadratic_cost, scale), "cost", lab)
            for lab, m in zip(self.plant_set.labels, self.members, strict=True)
        ]
        blocks = prob._constraint_blocks()
        nlp, runs = prob._run(costs, blocks, self.objective, starts, max_iter=max_iter, tol=tol)
        return prob._result(nlp, runs, scale, blocks, max_iter, tol, t0)

    def _result(self, nlp, runs, scale, blocks, max_iter, tol, t0, objective_kind=None) -> PlantSetResult:
        records, best = [], None
        for k0, run, status in runs:
            if run is None:
                records.append({"start": np.asarray(k0).tolist(), "status": status, "success": False})
                continue
            K = run.x[: nlp.p]
            reps = self.evaluate(K)
            feasible = all(p.passed for p in reps)
            val = self._objective_value(reps)
            rec = {
                "start": np.asarray(k0).tolist(),
                "gains": K.tolist(),
                "objective_value": val,
                "status": run.status,
                "iterations": run.iterations,
                "success": bool(run.success and feasible),
                "feasible": feasible,
            }
            records.append(rec)
            key = (not rec["success"], not feasible, val)
            if best is None or key < best[0]:
                best = (key, run, reps, rec)
        if best is None:
            raise RuntimeError("every IPOPT start failed: " + "; ".join(r["status"] for r in records))
        _, run, reps, rec = best
        compromise = False
        total_iter = sum(r.get("iterations", 0) for r in records)
        if not rec["feasible"]:
            # phase 1: the elastic problem (least total violation) from the best point; if it finds
            # a point meeting every requirement, phase 2 solves the design problem from there,
            # else the elastic optimum is the best compromise and its multipliers say what binds
            e_nlp, e_runs = self._run(
                nlp.costs, blocks, nlp.objective, [run.x[: nlp.p]], max_iter=max_iter, tol=tol, elastic=True
            )
            e_run = e_runs[0][1]
            if e_run is not None:
                total_iter += e_run.iterations
                e_reps = self.evaluate(e_run.x[: nlp.p])
                again = None
                if all(p.passed for p in e_reps):
                    again = self._run(
                        nlp.costs, blocks, nlp.objective, [e_run.x[: nlp.p]], max_iter=max_iter, tol=tol
                    )[1][0][1]
                if again is not None:
                    total_iter += again.iterations
                    a_reps = self.evaluate(again.x[: nlp.p])
                if again is not None and all(p.passed for p in a_reps):
                    run, reps = again, a_reps
                    records.append(
                        {
                            "start": "phase 1 (elastic)",
                            "gains": run.x[: nlp.p].tolist(),
                            "status": run.status,
                            "iterations": run.iterations,
                            "success": run.success,
                            "feasible": True,
                        }
                    )
                else:
                    compromise, nlp, run, reps = True, e_nlp, e_run, e_reps
        K = run.x[: nlp.p]
        feasible = all(p.passed for p in reps)
        success = bool(run.success and feasible and not compromise)
        leans_on = binding(nlp, run)
        gJ, gL = kkt_norms(nlp, run)
        worst = max(reps, key=lambda p: p.cost)
        said = verdict(reps, feasible, success, compromise, run.status, leans_on)
        return PlantSetResult(
            controller=DelayedOutputController(self.structure, K),
            objective=objective_kind or self.objective,
            objective_value=_worst_M1_of(reps)
            if objective_kind == "limit_cycle"
            else self._objective_value(reps),
            plants=reps,
            worst_plant=worst.label,
            feasible=feasible,
            success=success,
            compromise=compromise,
            status=run.status,
            iterations=total_iter,
            binding=leans_on,
            gradient_norm=gJ,
            lagrangian_gradient_norm=gL,
            verdict=said,
            wall_time_s=time.perf_counter() - t0,
            n_starts=len(records),
            n_converged=sum(1 for r in records if r["success"]),
            starts=tuple(records),
        )

    def _objective_value(self, reps) -> float:
        c = [p.cost for p in reps]
        return float(max(c) if self.objective == "worst" else np.mean(c))

    # -- second objective: the limit cycle -----------------------------------------------------
    def min_limit_cycle(
        self, *, initial_gains=None, max_iter: int = 300, tol: float = 1e-8
    ) -> PlantSetResult:
        """Gains minimising the worst predicted ``M1`` over the set subject to the other requirements
        (the far end of the Pareto front)."""
        t0 = time.perf_counter()
        r = self.constraints
        start = [np.asarray(initial_gains, float)] if initial_gains is not None else self._starts(1, 0, None)
        ref = max(r.max_limit_cycle_amplitude or 0.0, 1e-3)
        m1 = [
            _tag(LimitCycleBlock(m.plant, self.structure, ref, cut), "predicted_limit_cycle_amplitude", lab)
            for lab, m in zip(self.plant_set.labels, self.members, strict=True)
            for cut in self.cuts(m.plant)
        ]
        if not m1:
            raise ValueError("no plant of the set has a friction element, so there is no limit cycle")
        blocks = self._constraint_blocks(limit_cycle=False)
        nlp, runs = self._run(m1, blocks, "worst", start, max_iter=max_iter, tol=tol)
        return self._result(nlp, runs, ref, blocks, max_iter, tol, t0, objective_kind="limit_cycle")

    def pareto(
        self,
        n_points: int = 5,
        *,
        initial_gains=None,
        n_starts: int = 1,
        max_iter: int = 300,
        tol: float = 1e-8,
    ) -> ParetoFront:
        """``n_points`` designs from the cost optimum (no limit-cycle bound) to the smallest worst
        ``M1`` the other requirements allow, epsilon-constraint bounds evenly spaced between; each
        solve starts from the previous design.

        The least ``M1`` may be zero (gains with no stable limit cycle predicted), or the search for
        it may fail; either way the front aims at zero, and its far end is solved with a bound a
        thousandth of the cost optimum's ``M1`` (never "M1 <= 0"). Where the cost optimum predicts no
        cycle, or the search finds no smaller one, the front is that one point and ``note`` says why.
        """
        t0 = time.perf_counter()
        free = replace(self, constraints=replace(self.constraints, max_limit_cycle_amplitude=None))
        free.__dict__["members"] = self.members
        free.__dict__["_responses"] = self._responses
        a = free.solve(initial_gains=initial_gains, n_starts=n_starts, max_iter=max_iter, tol=tol)
        m_a = _worst_M1(a)
        pts = [ParetoPoint(None, a.objective_value, m_a, a)]
        if not m_a > 0:
            note = "the cost optimum predicts no stable limit cycle: nothing to trade"
            return ParetoFront(tuple(pts), time.perf_counter() - t0, note)
        b = self.min_limit_cycle(initial_gains=a.controller.gains, max_iter=max_iter, tol=tol)
        # a failed search's M1 (say at gains it left unstable) is no floor: aim at zero instead
        m_b = _worst_M1(b) if b.success else 0.0
        if not m_b < m_a:
            note = (
                f"the least-M1 search found no design below the cost optimum's M1 {m_a:.4g} "
                "(a local search result, not a proof)"
            )
            return ParetoFront(tuple(pts), time.perf_counter() - t0, note)
        prev = a
        for eps in np.linspace(m_a, m_b, n_points)[1:-1]:
            res = self.solve(
                max_limit_cycle_amplitude=float(eps),
                initial_gains=prev.controller.gains,
                n_starts=1,
                max_iter=max_iter,
                tol=tol,
            )
            pts.append(ParetoPoint(float(eps), res.objective_value, _worst_M1(res), res))
            if res.success:
                prev = res
        # the far end: least cost at (just above, the rows sit BACK_OFF inside) the least M1; if even
        # that is out of reach from there, the least-M1 design itself. M1 falls to zero by a jump (the
        # stable cycle meets the unstable one and both vanish), so a small positive bound asks for
        # "no cycle" without a zero limit.
        bound = m_b * (1 + 1e-4) if m_b > 0 else 1e-3 * m_a
        res = self.solve(
            max_limit_cycle_amplitude=bound,
            initial_gains=(b if b.success else prev).controller.gains,
            n_starts=1,
            max_iter=max_iter,
            tol=tol,
        )
        if not res.success and b.success:
            res = replace(b, objective="worst" if self.objective == "worst" else "mean")
            res = replace(res, objective_value=self._objective_value(res.plants))
        pts.append(ParetoPoint(bound, res.objective_value, _worst_M1(res), res))
        note = ""
        if not b.success:
            note = f"the least-M1 search did not converge ({b.status}); the front aims at M1 0"
        return ParetoFront(tuple(pts), time.perf_counter() - t0, note)


def _worst_M1_of(reps) -> float:
    return max((p.predicted_limit_cycle or {"M1": 0.0})["M1"] for p in reps)


def _worst_M1(res: PlantSetResult) -> float:
    return _worst_M1_of(res.plants)


def _tag(block, requirement: str, plant: str):
    block.requirement, block.plant_label = requirement, plant
    return block
