"""The ``delayed_output_lq`` method: check, synth, verify, sweep points and ``tune-limit-cycle`` (Kim)."""

from __future__ import annotations

import time

import numpy as np

from servosynth.errors import DesignFailure, InputError
from servosynth.methods.base import Command, Method, SynthOption
from servosynth.methods.delayed_output_lq.design import (
    BindingRow,
    KimDesign,
    KimStructure,
    ParetoRow,
    PlantMember,
    PredictedLimitCycle,
    SolverReport,
)
from servosynth.methods.delayed_output_lq.problems import (
    SPECTRAL_RADIUS_MEANING,
    control_law,
    controller,
    designs_for_requirements,
    linear_requirements,
    paper_evaluation,
    plant_set,
    plant_set_problem,
    problem,
    sampled_loop,
    structure,
    weight,
    worst_requirements,
)
from servosynth.methods.delayed_output_lq.spec import DelayedOutputLQSpec, DelayedOutputPaper
from servosynth.plant_specs.base import Factor
from servosynth.plants.linear import LinearPlant
from servosynth.results import Outcome, Requirement, VerificationResult, failed_requirements
from servosynth.spec_base import Requirements, as_array, check_psd, key_path
from servosynth.synthesis.delayed_output import DelayedOutputController

MAX_LOOP_ORDER = 60
"""Largest closed-loop order (plant + integrators + delay line) of a spec: the cost is an N²×N² solve."""


def _member(p) -> PlantMember:
    """One plant of the set (a synthesis :class:`~servosynth.synthesis.plant_set_design.PlantReport`)
    as the design records it; its margin checks keep the JSON's quantity names (``sensitivity_peak``)."""
    lc = p.predicted_limit_cycle
    return PlantMember(
        label=p.label,
        parameters=dict(p.parameters),
        cost=p.cost,
        spectral_radius=p.spectral_radius,
        requirements={
            Requirements.bounds.get(k, k): Requirement(r.value, r.limit, r.passed)
            for k, r in p.requirements.items()
        },
        predicted_limit_cycle=None if lc is None else PredictedLimitCycle(**lc),
        margins=dict(p.margins),
    )


class DelayedOutputLQ(Method):
    """Kim's delayed-output LQ design; its structure is ``T`` (the spec's ``sample_time``), ``h``,
    ``n_delays`` and the number of error integrators."""

    kind = "delayed_output_lq"
    title = "delayed-output digital tracking with error integrators (Kim)"
    Spec = DelayedOutputLQSpec
    Paper = DelayedOutputPaper
    Design = KimDesign
    plants = ("kim_flexible_joint", "linear")
    requirements = frozenset(
        {
            "settling_time",
            "overshoot",
            "steady_state_error",
            "limit_cycle_amplitude",
            "peak_effort",
            "max_sensitivity",
            "min_gain_margin_db",
            "min_phase_margin_deg",
        }
    )
    commands = (
        Command("tune-limit-cycle", "readjust gains to shrink the friction limit cycle", "tune_limit_cycle"),
    )
    synth_options = (
        SynthOption(
            "pareto",
            "N",
            "also compute N points of the front of cost against the predicted limit-cycle amplitude",
            "Pareto front",
        ),
    )

    def accepts(self, plant_spec) -> str | None:
        """Any plant whose model is a SISO :class:`LinearPlant` (the bundled joint, A/B/C, your own)."""
        plant = plant_spec.build()
        if not isinstance(plant, LinearPlant):
            return f"it needs a linear plant model, and {plant_spec.model!r} builds a {type(plant).__name__}"
        if plant.B.shape[1] != 1 or plant.C.shape[0] != 1:
            return "it needs a plant with one input and one output"
        return None

    def check(self, spec) -> None:
        if spec.sample_time is None:
            raise ValueError("sample_time: required for method delayed_output_lq")
        m = spec.method
        s = structure(spec)
        plant = spec.plant.build()
        if not np.any(plant.C):
            raise ValueError("plant.C: is zero, so the output sees no state")
        n = plant.n_states
        order = n + m.integrators + m.n_delays * m.h
        if order > MAX_LOOP_ORDER:
            raise ValueError(
                f"method.h: the delay line holds n_delays·h = {m.n_delays * m.h} samples, a closed loop of "
                f"order {order}; the exact cost handles order <= {MAX_LOOP_ORDER} (a smaller h or n_delays)"
            )
        check_psd(weight(spec, plant, s), "method.Q")
        v = spec.verification
        if not v.computational_delay < s.T:
            raise ValueError(
                f"verification.computational_delay: must be below sample_time ({s.T:g} s), "
                f"got {v.computational_delay:g} s"
            )
        m = spec.method
        elements = [fe.name for fe in plant.friction]
        if m.limit_cycle_element is not None and m.limit_cycle_element not in elements:
            raise ValueError(
                "method.limit_cycle_element: the plant has no friction element "
                f"{m.limit_cycle_element!r} (has: {', '.join(elements) or 'none'})"
            )
        for name in ("max_limit_cycle_amplitude", "pareto"):
            if getattr(m, name) and not elements:
                raise ValueError(
                    f"method.{name}: the plant has no Coulomb friction element, so no limit cycle to bound"
                )
        if m.plant_set is not None:
            try:
                plant_set(spec)
            except InputError as exc:
                raise ValueError(f"method.plant_set: {exc.problem}") from None
        if v.t_final < 2 * s.T:
            raise ValueError(
                f"verification.t_final: must span at least two samples ({2 * s.T:g} s), got {v.t_final:g} s"
            )
        loop = sampled_loop(plant, s)  # stabilisability and detectability: the design problem is not built
        for mode in np.linalg.eigvals(loop.A0):
            if abs(mode) < 1.0 - 1e-12:
                continue
            shift = loop.A0 - mode * np.eye(loop.A0.shape[0])
            for what, M in (
                ("stabilisable (a mode the command cannot move)", np.hstack([shift, loop.Bu[:, None]])),
                ("detectable (a mode the fed-back samples do not see)", np.vstack([shift, loop.S])),
            ):
                if np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.abs(M).max())) < shift.shape[0]:
                    raise ValueError(
                        f"plant: the sampled plant with integrators is not {what}: mode {complex(mode):.4g} "
                        f"at T = {s.T:g} s"
                    )
        names = s.gain_names
        if spec.paper is not None:
            sets = {"paper.gains": spec.paper.gains or {}}
            sets.update({f"paper.table1.{k}.gains": row.gains for k, row in spec.paper.table1.items()})
            for where, g in sets.items():
                extra = [k for k in g if k not in names]
                missing = [k for k in names if k not in g]
                has = f"this structure's gains: {', '.join(names)}"
                if g and extra:
                    raise ValueError(f"{key_path(where, extra[0])}: not a gain of this structure ({has})")
                if g and missing:
                    raise ValueError(f"{where}: missing {', '.join(missing)} ({has})")
            z = spec.paper.eq5
            if z is not None:
                if as_array(z.Phi, "paper.eq5.Phi").shape != (n, n):
                    raise ValueError(f"paper.eq5.Phi: must be {n}x{n} (the plant's states)")
                if len(z.Gamma) != n:
                    raise ValueError(f"paper.eq5.Gamma: must have {n} entries, got {len(z.Gamma)}")
                bad = [c for c in z.misprinted_columns if c > n]
                if bad:
                    raise ValueError(f"paper.eq5.misprinted_columns: column {bad[0]} of a {n}-column Phi")
            if spec.paper.table1:
                elements = [fe.name for fe in plant.friction]
                if spec.paper.friction_element not in elements:
                    raise ValueError(
                        f"paper.friction_element: the plant has no friction element "
                        f"{spec.paper.friction_element!r} (has: {', '.join(elements) or 'none'})"
                    )

    def structure(self, spec) -> KimStructure:
        return structure(spec)

    def controller(self, spec, design) -> DelayedOutputController:
        return controller(self.gains_of(spec, design))

    def sweep_factors(self, spec) -> dict[str, Factor]:
        def sensor_lag(data, v, opts):
            data.setdefault("verification", {})["sensor_lag"] = None if v <= 0 else v

        return {
            "sensor_lag": Factor(
                "sensor_lag",
                "s",
                "first-order sensor lag time constant (0 = none)",
                (0.0, 10.0),
                (0.0, spec.sample_time, 2 * spec.sample_time),
                sensor_lag,
            )
        }

    # -- synth ------------------------------------------------------------------------------------
    def synth(self, spec) -> KimDesign:
        t0 = time.perf_counter()
        s = structure(spec)
        if designs_for_requirements(spec):
            return self._synth_plant_set(spec, s, t0)
        prob, why = problem(spec, s)
        ok, bad = prob.is_stabilizable()
        if not ok:
            modes = ", ".join(f"{complex(z):.4g}" for z in bad)
            raise InputError("plant", f"augmented plant is not stabilisable (uncontrollable modes {modes})")
        m = spec.method
        try:
            res = prob.solve(n_starts=m.n_starts, seed=m.seed, max_iter=m.max_iter)
        except ValueError as exc:
            raise DesignFailure(str(exc)) from None
        except RuntimeError as exc:
            raise DesignFailure(f"solver failed: {exc}") from None
        req, metrics = linear_requirements(spec, prob.loop, res.controller.gains)
        failure = None
        if not res.success:
            outcome = Outcome.SOLVER_FAILED
            failure = (
                f"IPOPT did not converge ({res.status}) on any of {res.n_starts} starts; "
                "best point kept for inspection, not a design"
            )
        elif failed_requirements(req):
            outcome = Outcome.REQUIREMENT_FAILED
            failure = "requirement failed on the linear sampled loop: " + ", ".join(failed_requirements(req))
        else:
            outcome = Outcome.OK
        return KimDesign(
            structure=s,
            gains=res.gains,
            cost=res.cost,
            spectral_radius=res.spectral_radius,
            spectral_radius_meaning=SPECTRAL_RADIUS_MEANING,
            status=res.status,
            outcome=outcome,
            success=res.success,
            requirements=req,
            control_law=control_law(spec, s),
            timings_s={"solve": res.wall_time_s, "total": time.perf_counter() - t0},
            failure=failure,
            initial_condition=res.initial_condition,
            max_spectral_radius=res.max_spectral_radius,
            max_spectral_radius_reason=why,
            constraint_active=res.constraint_active,
            solver=SolverReport(
                status=res.status,
                iterations=res.iterations,
                gradient_norm=res.gradient_norm,
                lagrangian_gradient_norm=res.lagrangian_gradient_norm,
                n_starts=res.n_starts,
                n_converged=res.n_converged,
                wall_time_s=res.wall_time_s,
            ),
            linear_step=metrics,
            paper=self._paper_evaluation(spec, prob),
        )

    @staticmethod
    def _paper_evaluation(spec, prob):
        """The paper's eq (11) gains under the spec's cost, when the spec gives them."""
        if spec.paper is None or not spec.paper.gains:
            return None
        return paper_evaluation(spec, prob, spec.paper.gains)

    def _synth_plant_set(self, spec, s: KimStructure, t0: float) -> KimDesign:
        """The requirement-constrained design over the plant set (the nominal plant alone without one)."""
        from servosynth.synthesis.plant_set_design import ACTIVE_TOL

        m = spec.method
        rp, why = plant_set_problem(spec, s)
        for member in rp.members:
            ok, bad = member.is_stabilizable()
            if not ok:
                modes = ", ".join(f"{complex(z):.4g}" for z in bad)
                raise InputError(
                    "plant", f"augmented plant is not stabilisable (uncontrollable modes {modes})"
                )
        try:
            res = rp.solve(n_starts=m.n_starts, seed=m.seed, max_iter=m.max_iter)
            front = None
            if m.pareto:
                front = rp.pareto(m.pareto, initial_gains=res.controller.gains, max_iter=m.max_iter)
        except ValueError as exc:
            raise DesignFailure(str(exc)) from None
        except RuntimeError as exc:
            raise DesignFailure(f"solver failed: {exc}") from None
        nominal = res.plants[rp.plant_set.nominal]
        prob = rp.members[rp.plant_set.nominal]
        _, metrics = linear_requirements(spec, prob.loop, res.controller.gains)
        req = worst_requirements(res.plants)
        converged = res.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        if not converged:
            outcome = Outcome.SOLVER_FAILED
            failure = f"IPOPT did not converge ({res.status}); best point kept for inspection, not a design"
        elif not res.feasible:
            outcome, failure = Outcome.REQUIREMENT_FAILED, res.verdict
        else:
            outcome, failure = Outcome.OK, None
        spread = "largest over the plant set" if len(res.plants) > 1 else "the nominal plant"
        paper = None
        if spec.paper is not None and spec.paper.gains:
            paper = paper_evaluation(spec, problem(spec, s)[0], spec.paper.gains)
        return KimDesign(
            structure=s,
            gains=res.gains,
            cost=res.objective_value,
            spectral_radius=max(p.spectral_radius for p in res.plants),
            spectral_radius_meaning=f"{SPECTRAL_RADIUS_MEANING} ({spread})",
            status=res.status,
            outcome=outcome,
            success=converged,
            requirements=req,
            control_law=control_law(spec, s),
            timings_s={"solve": res.wall_time_s, "total": time.perf_counter() - t0},
            failure=failure,
            initial_condition=m.initial_condition,
            max_spectral_radius=rp.rmax,
            max_spectral_radius_reason=why,
            constraint_active=max(p.spectral_radius for p in res.plants) >= rp.rmax * (1 - ACTIVE_TOL),
            solver=SolverReport(
                status=res.status,
                iterations=res.iterations,
                gradient_norm=res.gradient_norm,
                lagrangian_gradient_norm=res.lagrangian_gradient_norm,
                n_starts=res.n_starts,
                n_converged=res.n_converged,
                wall_time_s=res.wall_time_s,
            ),
            linear_step=metrics,
            objective=res.objective,
            worst_plant=res.worst_plant,
            feasible=res.feasible,
            compromise=res.compromise,
            verdict=res.verdict,
            binding=[BindingRow(**b.as_dict()) for b in res.binding],
            plant_set=[_member(p) for p in res.plants],
            nominal_plant=nominal.label,
            pareto=None if front is None else [ParetoRow(**row) for row in front.table()],
            pareto_note=front.note if front is not None and front.note else None,
            paper=paper,
        )

    def summary(self, design: KimDesign) -> str:
        d = design
        lines = [f"method: {self.kind}   initial condition: {d.initial_condition}"]
        p = d.paper
        lines.append(f"  {'gain':<6}{'servosynth':>14}" + (f"{'paper':>12}" if p else ""))
        for k, v in d.gains.items():
            lines.append(f"  {k:<6}{v:>14.5g}" + (f"{p.gains[k]:>12.5g}" if p else ""))

        def row(label, ours, theirs, fmt="{:.6g}"):
            s = f"  {label:<22}{fmt.format(ours):>14}"
            if theirs is not None:
                s += f"{fmt.format(theirs):>12}"
            return s

        lines.append(row("cost J", d.cost, p.cost if p else None))
        lines.append(
            row("spectral radius", d.spectral_radius, p.spectral_radius if p else None)
            + f"   (bound {d.max_spectral_radius:.4g}"
            + (", active)" if d.constraint_active else ")")
        )
        for name, q in d.requirements.items():
            theirs = p.requirements[name].value if p and name in p.requirements else None
            verdict = "pass" if q.passed else "FAIL"
            lines.append(row(name, q.value, theirs) + f"   limit {q.limit:g}: {verdict}")
        s = d.solver
        lines.append(
            f"  solver: {s.status} after {s.iterations} iterations, |grad L| = "
            f"{s.lagrangian_gradient_norm:.2e}, {s.n_converged}/{s.n_starts} starts converged, "
            f"{s.wall_time_s:.2f} s"
        )
        members = d.plant_set or []
        if len(members) > 1:
            lines.append(f"  plant set ({d.objective} cost; worst: {d.worst_plant}):")
            for mb in members:
                lc = mb.predicted_limit_cycle.M1 if mb.predicted_limit_cycle else None
                fails = [k for k, q in mb.requirements.items() if not q.passed]
                lines.append(
                    f"    {mb.label:<36} J {mb.cost:<10.5g} rho {mb.spectral_radius:.4f}  "
                    f"M1 {'—' if lc is None else f'{lc:.3g}'}  "
                    + ("FAIL " + ", ".join(fails) if fails else "pass")
                )
        if d.verdict:
            lines.append(f"  verdict: {d.verdict}")
        for pt in d.pareto or []:
            bound = "—" if pt.M1_bound is None else f"{pt.M1_bound:.4g}"
            lines.append(
                f"  pareto: M1 bound {bound:<10} cost {pt.objective_value:<10.5g} worst M1 "
                f"{pt.worst_M1:.4g} ({pt.status})"
            )
        if d.pareto_note:
            lines.append(f"  pareto: {d.pareto_note}")
        lines.append(f"  control law: {d.control_law}")
        return "\n".join(lines)

    # -- verify -----------------------------------------------------------------------------------
    def verify(self, spec, design) -> VerificationResult:
        """Step and ramp on the nonlinear sampled-data loop at every plant of the set (the worst reported);
        limit cycles predicted per friction element at the nominal plant."""
        from servosynth.methods.delayed_output_lq.verify import verify_design

        return verify_design(spec, self.gains_of(spec, design))

    def verify_summary(self, result: VerificationResult) -> str:
        from servosynth.methods.delayed_output_lq.verify import verification_summary

        return verification_summary(result)

    def evaluate_point(self, spec, design, options) -> dict:
        from servosynth.methods.delayed_output_lq.verify import sweep_point

        return sweep_point(spec, self.gains_of(spec, design))

    # -- tune-limit-cycle: section IV's readjustment, automated ---------------------------------------
    def tune_limit_cycle(self, spec, design) -> dict:
        from servosynth.methods.delayed_output_lq.tune import tune_limit_cycle

        return tune_limit_cycle(spec, self.gains_of(spec, design))

    def tune_limit_cycle_summary(self, result: dict) -> str:
        from servosynth.methods.delayed_output_lq.tune import tune_summary

        return tune_summary(result)

    # -- report -----------------------------------------------------------------------------------
    def report_sections(self, spec, design, ctx) -> list:
        from servosynth.methods.delayed_output_lq.report import report_sections

        return report_sections(self, spec, design, ctx)

    def paper_rows(self, spec, design, ctx) -> list:
        from servosynth.methods.delayed_output_lq.report import paper_rows

        return paper_rows(spec, design, ctx)
