"""The design problems a ``delayed_output_lq`` spec poses: structure, LQ problem, plant set, linear checks.

:func:`structure` is where a spec's ``sample_time``, ``h``, ``n_delays`` and ``integrators`` are read;
everything after it takes that structure (a design carries it on), so the ``T`` a gains file states is
the one its simulations run at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from servosynth.errors import InputError
from servosynth.methods.delayed_output_lq.design import (
    KimStructure,
    LinearStep,
    PaperEvaluation,
)
from servosynth.results import Requirement
from servosynth.spec_base import as_matrix
from servosynth.synthesis.delayed_output import AugmentedLoop, DelayedOutputController, augment

SPECTRAL_RADIUS_MEANING = (
    "spectral radius of the closed-loop matrix of the sampled plant, integrators and delay line"
)


# -- the spec's design problem --------------------------------------------------------------------


def structure(spec) -> KimStructure:
    """The controller structure the spec states (its ``sample_time`` and method section)."""
    m = spec.method
    return KimStructure(T=spec.sample_time, h=m.h, n_delays=m.n_delays, integrators=m.integrators)


def weight(spec, plant, s: KimStructure) -> np.ndarray:
    """``method.Q`` as the weight on (x, integrators) of the cost (8), (n + m) x (n + m)."""
    n = plant.n_states + s.integrators
    return as_matrix(spec.method.Q, "method.Q", (n, n))


def spectral_radius_bound(spec, s: KimStructure) -> tuple[float, str]:
    """The bound on the closed-loop spectral radius at ``s`` and why it has that value."""
    if spec.method.max_spectral_radius is not None:
        return spec.method.max_spectral_radius, "method.max_spectral_radius from the spec"
    from servosynth.synthesis.spectral_radius import default_max_spectral_radius

    return default_max_spectral_radius(s.T, spec.requirements.settling_time)


def problem(spec, s: KimStructure):
    """The LQ design problem (:class:`~servosynth.synthesis.lq_problem.DelayedOutputProblem`)
    of the spec's plant at the structure ``s``, and why its spectral-radius bound has its value."""
    from servosynth.synthesis.lq_problem import DelayedOutputProblem

    m = spec.method
    plant = spec.plant.build()
    rmax, why = spectral_radius_bound(spec, s)
    return DelayedOutputProblem(plant, s.sampled, weight(spec, plant, s), m.R, m.initial_condition, rmax), why


def sampled_loop(plant, s: KimStructure) -> AugmentedLoop:
    """``plant`` sampled at ``s.T`` with its integrators and delay line (eqs (6)-(7))."""
    Phi, Gamma = plant.discretize(s.T)
    return augment(Phi, Gamma, plant.C, s.sampled)


def control_law(spec, s: KimStructure) -> str:
    """The law the gains belong to, written out for the structure and the spec's units."""
    names = s.gain_names
    d = s.n_delays
    y_terms = [f"{names[0]} y(k)"] + [f"{names[i]} y(k-{i * s.h})" for i in range(1, d + 1)]
    xi = [f"{names[d + 1 + j]} xi{j + 1}(k)" for j in range(s.integrators)]
    m = s.integrators
    upd = [f"xi{j + 1}(k+1) = xi{j + 1}(k) + T xi{j + 2}(k)" for j in range(m - 1)]
    upd.append(f"xi{m}(k+1) = xi{m}(k) + T (y(k) - r(k))")
    u_unit, y_unit = spec.plant.io_units()
    return (
        f"u(k) = -({' + '.join(y_terms + xi)}); " + "; ".join(upd) + f"; T = {s.T:g} s; "
        f"y and r in {y_unit}, u in {u_unit}; u(k) is held from kT "
        f"(plus any computational delay) to (k+1)T; y(k-i) are past samples, y(k-i) = y(0) before the start"
    )


def controller(design) -> DelayedOutputController:
    """The sampled-data controller of a design (or gains) and its structure."""
    try:
        return DelayedOutputController.from_dict(design.structure.sampled, design.gains)
    except KeyError as exc:
        raise InputError("gains", f"{exc.args[0]} for the spec's controller structure") from None


def linear_requirements(spec, loop: AugmentedLoop, K) -> tuple[dict, LinearStep]:
    """Step requirements evaluated on the linear sampled closed loop (at the sample instants)."""
    from servosynth.verification.checks import step_metrics

    T = loop.structure.T
    horizon = max(30.0, 6.0 * (spec.requirements.settling_time or 5.0))
    n = int(math.ceil(horizon / T))
    y = loop.step_response(K, n)
    sm = step_metrics(np.arange(n) * T, y, 1.0)
    metrics = {"overshoot": float(sm.overshoot), "settling_time": float(sm.settling_time)}
    r = spec.requirements
    req = {
        name: Requirement.upper(metrics[name], getattr(r, name), "linear sampled loop")
        for name in ("settling_time", "overshoot")
        if getattr(r, name) is not None
    }
    return req, LinearStep(**metrics)


def paper_evaluation(spec, prob, gains: dict[str, float]) -> PaperEvaluation:
    """Cost, spectral radius and linear step figures of the paper's gains under the design problem."""
    try:
        c = DelayedOutputController.from_dict(prob.structure, gains)
    except KeyError as exc:
        raise InputError("paper.gains", f"{exc.args[0]} for the spec's controller structure") from None
    req, metrics = linear_requirements(spec, prob.loop, c.gains)
    return PaperEvaluation(
        gains=c.gains_dict(),
        cost=prob.cost(c.gains),
        spectral_radius=prob.loop.spectral_radius(c.gains),
        linear_step=metrics,
        requirements=req,
    )


def simulate_loop(spec, controller, reference, *, plant=None, **kw):
    """The spec's nonlinear sampled-data loop (its verification section's signal chain), on ``plant``
    (default the spec's own)."""
    from servosynth.verification.sampled import simulate

    v = spec.verification
    loop = kw.pop("loop", v.loop_options())
    plant = spec.plant.build() if plant is None else plant
    return simulate(plant, controller, reference, v.t_final, loop=loop, **kw)


DESIGN_REQUIREMENTS = (
    "overshoot",
    "settling_time",
    "max_sensitivity",
    "min_gain_margin_db",
    "min_phase_margin_deg",
)
"""The spec's requirements the requirement-constrained design imposes (the synthesis layer's
constraints of the same names)."""


def designs_for_requirements(spec) -> bool:
    """Whether synth solves the requirement-constrained (robust) problem rather than the plain LQ one."""
    m, r = spec.method, spec.requirements
    asked = m.requirements_as_constraints and any(getattr(r, k) is not None for k in DESIGN_REQUIREMENTS)
    return bool(m.plant_set is not None or m.max_limit_cycle_amplitude is not None or m.pareto or asked)


def plant_set(spec):
    """The spec's :class:`~servosynth.synthesis.plant_set_design.PlantSet`, built from
    ``method.plant_set`` (the nominal plant alone without one)."""
    from servosynth.synthesis.plant_set_design import PlantSet

    plant = spec.plant.build()
    section = spec.method.plant_set
    if section is None:
        return PlantSet.single(plant)
    try:
        if section.variants is not None:
            changes = [v.model_dump(include={"A", "B", "C"}, exclude_none=True) for v in section.variants]
            labels = [v.label for v in section.variants]
            return PlantSet.from_variants(plant, changes, labels=labels, include_base=section.include_nominal)

        def build(**values):
            return spec.plant.with_parameters(**values).build()

        params = {p.name: p.value for p in spec.plant.parameters()}
        return PlantSet.over_parameter(
            build,
            section.parameter,
            params,
            values=section.values,
            scale=section.scale,
            bounds=section.range,
            n=section.n,
        )
    except ValueError as exc:
        raise InputError("method.plant_set", str(exc)) from None


def plant_set_problem(spec, s: KimStructure):
    """The requirement-constrained problem of a spec over its plant set at the structure ``s``."""
    from servosynth.synthesis.plant_set_design import DesignConstraints, PlantSetProblem

    m, r = spec.method, spec.requirements
    prob, why = problem(spec, s)
    imposed = {k: getattr(r, k) for k in DESIGN_REQUIREMENTS} if m.requirements_as_constraints else {}
    req = DesignConstraints(
        **imposed,
        max_spectral_radius=prob.max_spectral_radius,
        max_limit_cycle_amplitude=m.max_limit_cycle_amplitude,
        limit_cycle_cut=m.limit_cycle_element,
    )
    try:
        rp = PlantSetProblem(
            plant_set(spec), prob.structure, prob.Q, m.R, m.initial_condition, req, m.objective
        )
    except ValueError as exc:
        raise InputError("method", str(exc)) from None
    return rp, why


@dataclass(frozen=True)
class LabelledChecks:
    label: str
    requirements: dict


def worst_requirements(reports) -> dict:
    """Each requirement at its worst plant of a plant set (passed only when it holds at every plant),
    named as the spec names it."""

    out = {}
    names = dict.fromkeys(k for rep in reports for k in rep.requirements)
    for k in names:
        checks = [(rep.label, rep.requirements[k]) for rep in reports if k in rep.requirements]
        lower = checks[0][1].kind == "min"
        label, worst = (min if lower else max)(checks, key=lambda lc: lc[1].value)
        where = f"worst of {len(checks)} plants: {label}" if len(checks) > 1 else "linear sampled loop"
        out[k] = Requirement(
            float(worst.value),
            float(worst.limit),
            all(c.passed for _, c in checks),
            where + (" (a lower limit)" if lower else ""),
        )
    return out
