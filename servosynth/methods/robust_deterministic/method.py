"""The ``robust_deterministic`` method: the Riccati design, Γ-sets, μ* three ways, pick-and-place runs."""

from __future__ import annotations

import time

import numpy as np

from servosynth.methods.base import Method
from servosynth.methods.robust_deterministic.design import (
    Condition,
    KangDesign,
    KangStructure,
    MuStar,
    RhoBound,
)
from servosynth.methods.robust_deterministic.spec import RobustDeterministicPaper, RobustDeterministicSpec
from servosynth.plants.kang_scara import MU_PAPER
from servosynth.results import Outcome, Requirement, VerificationResult, failed_requirements
from servosynth.spec_base import as_matrix, check_psd
from servosynth.synthesis.robust_deterministic import ControlLaw, frozen_forms, khalil_mu_bound
from servosynth.synthesis.robust_deterministic import design as riccati_design


def _task(spec):
    from servosynth.verification.kang import PickAndPlace

    t = spec.method.task
    return PickAndPlace(tuple(tuple(w) for w in t.waypoints), tuple(t.durations), t.t_pick, t.t_place)


def _grids(spec):
    lo, hi = spec.plant.payload_range
    return np.linspace(0.0, np.pi, spec.method.theta2_grid), np.array(sorted({lo, hi}))


def _interval(iv):
    return [float(iv[0]), None if not np.isfinite(iv[1]) else float(iv[1])]


def _cl(spf, d):
    from servosynth.synthesis.robust_deterministic import full_loop

    As, Af = full_loop(spf, d.Kbar, d.linearised_gain)
    return As + Af / spf.mu


def _fmt_iv(iv):
    return f"({iv[0]:.4g}, {'∞' if iv[1] is None else f'{iv[1]:.4g}'})"


def _law(gains: dict) -> ControlLaw:
    K = np.array([[gains[f"Kbar_{i}{j}"] for j in range(1, 5)] for i in range(1, 3)])
    return ControlLaw(K, gains["gamma1"], gains["epsilon"], gains["rho"])


def _design_with(spec, gains):
    """The spec's design with the law of ``gains`` (no LMI: the simulations need only the law)."""
    from dataclasses import replace

    m = spec.method
    robot = spec.plant.build()
    Q = as_matrix(m.Q, "method.Q", (4, 4))
    d = riccati_design(robot, Q, m.gamma0, m.gamma1, m.epsilon, m.rho, lmi=False)
    law = _law(gains)
    return robot, replace(d, Kbar=law.Kbar, gamma1=law.gamma1, epsilon=law.epsilon, rho=law.rho)


CONTROL_LAW = (
    "τ = M̂(θ) (θ̈d − Kbar x) + Ĉ(θ, θ̇) θ̇ + v with x = [θ − θd, θ̇ − θ̇d] (eq 4.13 order) and the robust term "
    "v = −ρ-bound saturation of γ1 B_o^T P x with boundary layer ε (eqs 3.7-3.11); gains Kbar (1/s², 1/s), "
    "γ1, ε, ρ; joint angles in rad, torques in N·m"
)

SAMPLED_LOOP = "sampled loop stable (law linearised at z=0)"
"""The condition (and the requirement ``stable``) on the sampled, delayed loop at the spec's T."""


class RobustDeterministic(Method):
    """Kang's robust deterministic law; its structure is continuous, or digital at the spec's
    ``sample_time`` with ``method.computational_delay``."""

    kind = "robust_deterministic"
    title = "robust deterministic control with parasitic dynamics (Kang, Horowitz, Leitmann)"
    Spec = RobustDeterministicSpec
    Paper = RobustDeterministicPaper
    Design = KangDesign
    plants = ("kang_scara",)
    requirements = frozenset()
    slow_sweep = True

    def check(self, spec) -> None:
        m = spec.method
        if spec.verification.model_fields_set:
            raise ValueError(
                f"verification.{sorted(spec.verification.model_fields_set)[0]}: method robust_deterministic "
                "does not read the verification section (its verify runs method.task on the arm)"
            )
        check_psd(as_matrix(m.Q, "method.Q", (4, 4)), "method.Q")
        if spec.sample_time is None and m.computational_delay > 0:
            raise ValueError(
                "method.computational_delay: belongs to the digital version: give sample_time, or set it to 0"
            )
        if spec.sample_time is not None and not m.computational_delay < spec.sample_time:
            raise ValueError(
                f"method.computational_delay: must be below sample_time ({spec.sample_time:g} s), "
                f"got {m.computational_delay:g} s"
            )
        if spec.paper is not None:
            for name in ("continuous_design", "discrete_design"):
                d = getattr(spec.paper, name)
                if d is None:
                    continue
                check_psd(as_matrix(d.Q, f"paper.{name}.Q", (4, 4)), f"paper.{name}.Q")
                if d.sample_time is not None and d.computational_delay is not None:
                    if not d.computational_delay < d.sample_time:
                        raise ValueError(
                            f"paper.{name}.computational_delay: must be below its sample_time "
                            f"({d.sample_time:g} s), got {d.computational_delay:g} s"
                        )

    def structure(self, spec) -> KangStructure:
        T = spec.sample_time
        return KangStructure(sample_time=T, computational_delay=spec.method.computational_delay if T else 0.0)

    def synth(self, spec) -> KangDesign:
        from servosynth.verification.kang import digital_study, linear_mu_star_grid, mu_star_simulation

        t_all = time.perf_counter()
        m = spec.method
        s = self.structure(spec)
        robot = spec.plant.build()
        task = _task(spec)
        Q = as_matrix(m.Q, "method.Q", (4, 4))
        d = riccati_design(
            robot, Q, m.gamma0, m.gamma1, m.epsilon, m.rho, velocity_bound=task.peak_velocity()
        )
        timings = dict(d.timings)
        th, pl = _grids(spec)
        lin = linear_mu_star_grid(robot, d, d.gamma1, th, pl)
        linr = linear_mu_star_grid(robot, d, d.linearised_gain, th, pl)
        timings["linear_mu_star_s"] = lin["wall_time_s"] + linr["wall_time_s"]
        t0 = time.perf_counter()
        forms = [s for *_, s in frozen_forms(robot, th, pl)]
        mb, binfo = khalil_mu_bound(forms, d.Kbar, d.gamma1)
        timings["mu_bound_s"] = time.perf_counter() - t0
        sim = None
        if m.mu_star_simulation is not None:
            ms = m.mu_star_simulation
            sim = mu_star_simulation(robot, d, task, ms.lo, ms.hi, ms.steps)
            timings["mu_star_simulation_s"] = sim.wall_time_s
        digital = None
        if s.sample_time is not None:
            digital = digital_study(robot, d, s.sample_time, s.computational_delay, th, pl)
            timings["digital_s"] = digital.pop("wall_time_s")
        assumptions = {
            k: {"holds": v.holds, "margin": v.margin, "detail": v.detail} for k, v in d.assumptions.items()
        }
        conditions = {"(3.12) rho bound": assumptions.pop("(3.12) 0 ≤ ρ < bound")}
        bad = [k for k in assumptions if not assumptions[k]["holds"]]
        requirements = {}
        if digital is not None:
            rad = digital["linearised_delay" if s.computational_delay > 0 else "linearised_no_delay"]
            rad_name = "sampled linear loop (law linearised at z=0), worst frozen configuration"
            # the theory is continuous-time: its guarantees say nothing about the sampled, delayed loop
            conditions[SAMPLED_LOOP] = {
                "holds": bool(rad < 1.0),
                "margin": float(1.0 - rad),
                "detail": f"spectral radius {rad:.4f} at T = {s.sample_time:g} s with a "
                f"{s.computational_delay:g} s delay, worst frozen configuration",
            }
            # a loop unstable about z = 0 never settles: the design fails at this T, whatever the theory
            requirements["stable"] = Requirement(
                float(rad), 1.0, bool(rad < 1.0), "spectral radius of the " + rad_name
            )
        else:
            rad = float(max(np.max(np.linalg.eigvals(_cl(f, d)).real) for f in forms))
            rad_name = "max real part of the continuous linear loop eigenvalues (law linearised at z=0), 1/s"
        gains = {"gamma1": d.gamma1, "epsilon": d.epsilon, "rho": d.rho}
        for i in range(d.Kbar.shape[0]):
            for j in range(d.Kbar.shape[1]):
                gains[f"Kbar_{i + 1}{j + 1}"] = float(d.Kbar[i, j])
        failure, outcome = None, Outcome.OK
        if not d.Gamma_star:
            failure, outcome = "Γ* = Γ1 ∩ Γ2 is empty (Assumption 4 fails)", Outcome.INFEASIBLE
        elif bad:
            failure, outcome = "assumption failed: " + ", ".join(bad), Outcome.INFEASIBLE
        elif failed_requirements(requirements):
            c = conditions[SAMPLED_LOOP]
            failure = f"stable: the sampled loop (law linearised at z=0) is unstable: {c['detail']}"
            outcome = Outcome.REQUIREMENT_FAILED
        timings["total"] = time.perf_counter() - t_all
        return KangDesign(
            structure=s,
            gains=gains,
            cost=None,
            spectral_radius=rad,
            spectral_radius_meaning=rad_name,
            status="design complete" if not bad else "assumption failed: " + ", ".join(bad),
            outcome=outcome,
            success=True,
            requirements=requirements,
            control_law=CONTROL_LAW,
            timings_s=timings,
            failure=failure,
            riccati_K=d.K.tolist(),
            riccati_residual=d.riccati_residual,
            beta=d.inertia.beta,
            B_o=d.inertia.B_o,
            inertia_eigenvalue_range=[d.inertia.lambda_min, d.inertia.lambda_max],
            Gamma_1=_interval(d.Gamma_1),
            Gamma_2=[_interval(i) for i in d.Gamma_2],
            Gamma_star=[_interval(i) for i in d.Gamma_star],
            rho_bound=RhoBound(lyapunov=d.rho_bound_lyapunov, lmi=d.rho_bound_lmi),
            rho_lmi_solver=d.rho_lmi_info,
            mu=robot.parasitics.mu,
            mu_star=MuStar(
                bound=mb,
                linear=lin["min"],
                linear_at=lin["at"],
                linear_with_rho_linearised=linr["min"],
                simulation=None if sim is None else [sim.stable_at * MU_PAPER, sim.unstable_at * MU_PAPER],
            ),
            mu_star_in_units_of_mu=MuStar(
                bound=mb / MU_PAPER,
                linear=lin["min"] / MU_PAPER,
                linear_with_rho_linearised=linr["min"] / MU_PAPER,
                simulation=None if sim is None else [sim.stable_at, sim.unstable_at],
            ),
            mu_bound_constants=binfo,
            mu_star_simulation_runs=[] if sim is None else [list(r) for r in sim.runs],
            assumptions={k: Condition(**v) for k, v in assumptions.items()},
            conditions={k: Condition(**v) for k, v in conditions.items()},
            alphas={k: (float(v) if not isinstance(v, str) else v) for k, v in d.alphas.items()},
            digital=digital,
            parasitics=robot.parasitics.note,
        )

    def summary(self, design: KangDesign) -> str:
        d = design
        ms, mu = d.mu_star, d.mu_star_in_units_of_mu
        lines = [
            f"method: {self.kind} (Kang, Horowitz, Leitmann)",
            f"  B_o = {d.B_o:.5g} 1/(kg·m²)   β = {d.beta:.5f}   μ = {d.mu:.4g} s",
            f"  Γ1 = {_fmt_iv(d.Gamma_1)}   Γ2 = "
            + " ∪ ".join(_fmt_iv(i) for i in d.Gamma_2)
            + "   Γ* = "
            + (" ∪ ".join(_fmt_iv(i) for i in d.Gamma_star) or "∅"),
            f"  ρ bound (3.12): Lyapunov P {d.rho_bound.lyapunov:.4g}, "
            f"LMI P {d.rho_bound.lmi:.4g}"
            f"   (ρ = {d.gains['rho']:g}: "
            f"{'ok' if d.conditions['(3.12) rho bound'].holds else 'exceeds'})",
            f"  μ*: theory bound {ms.bound:.3g} s ({mu.bound:.3g} μ); "
            f"linear (ρ=0) {ms.linear:.3g} s "
            f"({mu.linear:.3g} μ); linearised ρ {mu.linear_with_rho_linearised:.3g} μ",
        ]
        if ms.simulation is not None:
            lines.append(
                f"  μ* by simulation: stable at {mu.simulation[0]:.3g} μ, "
                f"unstable at {mu.simulation[1]:.3g} μ"
            )
        if d.digital:
            lines.append(
                "  digital spectral radius (worst configuration): "
                + ", ".join(f"{k} {v:.4f}" for k, v in d.digital.items())
            )
        lines.append("  assumptions:")
        for k, v in d.assumptions.items():
            lines.append(f"    {'ok  ' if v.holds else 'FAIL'} {k}   margin {v.margin:.4g}")
        # a condition fails the design only as a requirement (the sampled loop's stability); (3.12) is
        # sufficient for the theory's guarantee, not necessary, so unmet it is a caveat, not a failure
        lines.append("  conditions:")
        for k, v in d.conditions.items():
            mark = "ok  " if v.holds else ("FAIL" if k == SAMPLED_LOOP else "unmet (sufficient only)")
            lines.append(f"    {mark} {k}   margin {v.margin:.4g}")
        lines.append("  timings: " + ", ".join(f"{k} {v:.2f}" for k, v in d.timings_s.items()))
        return "\n".join(lines)

    @staticmethod
    def _run(s: KangStructure, robot, d, task, payload, mu_scale=1.0):
        from servosynth.verification.kang import simulate_task

        return simulate_task(
            robot,
            d,
            task,
            scale=mu_scale,
            payload=payload,
            sample_time=s.sample_time,
            computational_delay=s.computational_delay,
        )

    def verify(self, spec, design) -> VerificationResult:
        """Pick-and-place with and without the payload, continuous or digital (the structure's T)."""
        from servosynth.verification.kang import instability

        t_all = time.perf_counter()
        law = self.gains_of(spec, design)
        robot, d = _design_with(spec, law.gains)
        task = _task(spec)
        runs = {}
        for name, mass in (("no_payload", 0.0), ("payload", spec.plant.payload_range[1])):
            t0 = time.perf_counter()
            sol = self._run(law.structure, robot, d, task, mass)
            bad, why = instability(sol, task)
            runs[name] = {
                "stable": not bad,
                "reason": why,
                "max_abs_error_rad": sol.max_abs_error().tolist(),
                "max_abs_torque_Nm": np.max(np.abs(sol.tau), axis=0).tolist(),
                "friction_events": sol.stats["n_events"],
                "wall_time_s": time.perf_counter() - t0,
            }
        reqs = {
            k: Requirement(None, None, v["stable"], f"pick-and-place {k.replace('_', ' ')}: {v['reason']}")
            for k, v in runs.items()
        }
        return VerificationResult(
            method=self.kind,
            gains=dict(law.gains),
            requirements=reqs,
            timings_s={
                **{k: v["wall_time_s"] for k, v in runs.items()},
                "total": time.perf_counter() - t_all,
            },
            extra={"runs": runs},
        )

    def verify_summary(self, result: VerificationResult) -> str:
        lines = ["pick-and-place simulation (robust deterministic law):"]
        for k, v in result.extra["runs"].items():
            e = ", ".join(f"{x:.3g}" for x in v["max_abs_error_rad"])
            lines.append(
                f"  {k:<11} {'stable' if v['stable'] else 'UNSTABLE'}  max |e| = [{e}] rad  ({v['reason']}; "
                f"{v['wall_time_s']:.1f} s)"
            )
        return "\n".join(lines)

    def evaluate_point(self, spec, design, options) -> dict:
        from servosynth.verification.kang import instability

        law = self.gains_of(spec, design)
        robot, d = _design_with(spec, law.gains)
        task = _task(spec)
        sol = self._run(
            law.structure, robot, d, task, options.get("payload", 0.0), options.get("mu_scale", 1.0)
        )
        bad, _ = instability(sol, task)
        nan = float("nan")
        if sol.diverged:
            return {
                "stable": False,
                "limit_cycle_amplitude": nan,
                "steady_state_error": nan,
                "overshoot": nan,
                "peak_effort": nan,
            }
        t_last = task.t_final - task.durations[-1]  # start of the final dwell
        e = sol.tracking_error()
        late = sol.t >= t_last
        wp = np.asarray(task.waypoints, float)
        move = np.maximum(np.max(np.abs(np.diff(wp, axis=0)), axis=0), 1e-12)
        tail = sol.t >= task.t_final - 0.4
        return {
            "stable": not bad,
            "limit_cycle_amplitude": float(0.5 * np.max(np.ptp(sol.q[tail], axis=0)))
            if tail.sum() >= 3
            else nan,
            "steady_state_error": float(np.max(np.abs(e[-1]))),
            "overshoot": float(np.max(np.max(np.abs(e[late]), axis=0) / move)),
            "peak_effort": float(np.max(np.abs(sol.tau))),
        }

    def report_sections(self, spec, design, ctx) -> list:
        from servosynth.methods.robust_deterministic.report import report_sections

        return report_sections(self, spec, design, ctx)

    def paper_rows(self, spec, design, ctx) -> list:
        from servosynth.methods.robust_deterministic.report import paper_rows

        return paper_rows(spec, design, ctx)
