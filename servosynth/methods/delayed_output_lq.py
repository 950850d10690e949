"""Method ``delayed_output_lq``: delayed-output digital tracking with error integrators (Kim, flexible joint).

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints". Works on
any SISO linear plant (the bundled flexible joint or a user's A, B, C): gains minimising the quadratic
cost (8) under a spectral-radius bound, the nonlinear sampled-data loop with sticking Coulomb friction
for verification, the hybrid describing function at every friction element, and the readjustment of
section IV (``tune-limit-cycle``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from servosynth.errors import DesignFailure, InputError
from servosynth.methods.base import Method
from servosynth.plant_specs.base import Factor
from servosynth.plants.linear import LinearPlant
from servosynth.results import DesignResult, Outcome, Requirement, VerificationResult, failed_requirements
from servosynth.spec_base import StrictModel, VectorOrMatrix, as_array, as_matrix, check_psd, key_path
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.synthesis.delayed_output_lq import DelayedOutputProblem, default_max_spectral_radius

MAX_LOOP_ORDER = 60
"""Largest closed-loop order (plant + integrators + delay line) of a spec: the cost is an N²×N² solve."""

SPECTRAL_RADIUS_MEANING = (
    "spectral radius of the closed-loop matrix of the sampled plant, integrators and delay line"
)


class PlantVariant(StrictModel):
    """A variant of a linear plant: A, B and/or C replaced, the rest (friction, disturbance) kept."""

    label: str | None = None
    A: list[list[float]] | None = None
    B: list[float] | list[list[float]] | None = None
    C: list[float] | list[list[float]] | None = None


class PlantSetSpec(StrictModel):
    """The plants one design must serve: a parameter of the plant over a range, or variants of A, B, C."""

    parameter: str | None = Field(
        None,
        description="a parameter of the plant section (`servosynth sweep SPEC --list-factors` lists "
        "the factors; the plant's parameters are e.g. J for Kim, inertia_scale.<name> for a linear plant)",
    )
    scale: tuple[float, float] | None = Field(None, description="multiples of the parameter's spec value")
    range: tuple[float, float] | None = Field(None, description="the parameter's range in its own unit")
    values: list[float] | None = Field(None, min_length=1, description="the parameter's values")
    n: int = Field(3, ge=2, le=50, description="samples of a scale or range: both ends and the interior")
    variants: list[PlantVariant] | None = Field(None, min_length=1)
    include_nominal: bool = Field(True, description="with variants: the spec's plant as the first member")

    @model_validator(mode="after")
    def _one_shape(self):
        if (self.parameter is None) == (self.variants is None):
            raise ValueError("give either parameter (with scale, range or values) or variants")
        if self.parameter is not None:
            given = [k for k in ("scale", "range", "values") if getattr(self, k) is not None]
            if len(given) != 1:
                raise ValueError("with parameter, give exactly one of scale, range, values")
        return self

    def section(self) -> dict:
        """The mapping :func:`servosynth.synthesis.robust.plant_set_from_dict` reads."""
        if self.variants is not None:
            vs = [{k: v for k, v in var.model_dump().items() if v is not None} for var in self.variants]
            return {"variants": vs, "include_nominal": self.include_nominal}
        out = {"parameter": self.parameter}
        for k in ("scale", "range", "values"):
            if getattr(self, k) is not None:
                out[k] = list(getattr(self, k))
        if self.values is None:
            out["n"] = self.n
        return out


class DelayedOutputLQSpec(StrictModel):
    """Delayed-output feedback with discrete error integrators, gains minimising eq (8)."""

    kind: Literal["delayed_output_lq"]
    h: int = Field(2, ge=1, description="basic delay between fed-back output samples, samples")
    n_delays: int = Field(3, ge=0, le=20, description="delayed samples fed back besides y(k)")
    integrators: int = Field(2, ge=1, le=3, description="discrete error integrators (1 step, 2 ramp)")
    Q: VectorOrMatrix = Field(description="weight on (x, integrators): a diagonal list or a full PSD matrix")
    R: float = Field(1.0, gt=0, description="weight on u^2")
    initial_condition: Literal["literal", "relaxed"] = Field(
        "literal",
        description="literal: eq (9), y = 1, all else 0 (spring stretched); relaxed: plant at rest at y = 1",
    )
    max_spectral_radius: float | None = Field(
        None,
        gt=0,
        lt=1,
        description="bound on the closed-loop spectral radius; default exp(-4T/settling_time), else 0.99",
    )
    n_starts: int = Field(4, ge=1, le=200, description="IPOPT multi-start count")
    seed: int = Field(0, ge=0, description="seed of the multi-start generator")
    max_iter: int = Field(300, ge=1, le=100_000, description="IPOPT iteration limit per start")
    requirements_as_constraints: bool = Field(
        True,
        description="impose the spec's requirements (overshoot, settling time, margins) on the design at "
        "every plant; false: the plain minimum of the cost (8) under the spectral-radius bound, as Kim",
    )
    plant_set: PlantSetSpec | None = Field(None, description="design for these plants at once")
    objective: Literal["worst", "mean"] = Field("worst", description="of the cost (8) over the plant set")
    max_limit_cycle_amplitude: float | None = Field(
        None,
        gt=0,
        description="bound on the predicted (describing-function) limit-cycle amplitude M1 at "
        "every plant, output units",
    )
    limit_cycle_element: str | None = Field(
        None,
        description="the friction element the describing function cuts the loop at (default: every "
        "friction element of the plant, the bound holding at each)",
    )
    pareto: int = Field(
        0,
        ge=0,
        le=20,
        description="points of the front of cost against predicted M1 that synth also "
        "computes (0: none; `synth --pareto N` overrides)",
    )


class DescribingFunctionValues(StrictModel):
    omega: float = Field(gt=0, description="rad/s")
    M_volts: float = Field(gt=0, description="friction-element torque amplitude in motor volts, M R / Kt")
    M1: float = Field(gt=0, description="output amplitude, output units")


class MeasuredValues(StrictModel):
    omega: float | None = Field(None, gt=0, description="rad/s (None: not printed or a misprint)")
    M1: float = Field(ge=0, description="output amplitude, output units (0: no limit cycle)")


class Table1Row(StrictModel):
    gains: dict[str, float]
    describing_function: DescribingFunctionValues
    actual_system: MeasuredValues | None = None


class PrintedZOH(StrictModel):
    Phi: list[list[float]] = Field(description="printed e^{AT}")
    Gamma: list[float] = Field(description="printed ZOH input column")
    misprinted_columns: list[Annotated[int, Field(ge=1)]] = Field(
        default_factory=lambda: [4], description="1-based columns of Phi known to be misprinted"
    )
    tolerance: float = Field(0.0015, gt=0, description="absolute, the print precision of the other entries")


class DelayedOutputPaper(StrictModel):
    """Values Kim's paper prints: the gains of eq (11) and Table 1 (gain sets, DF and measured cycles)."""

    gains: dict[str, float] | None = Field(None, description="eq (11)")
    eq5: PrintedZOH | None = Field(None, description="eq (5): the printed ZOH of the plant at sample_time")
    table1: dict[str, Table1Row] = Field(default_factory=dict)
    friction_element: str = Field(
        "motor", description="friction element Table 1's describing function cuts the loop at"
    )
    describing_function_tolerance: float = Field(
        0.05, gt=0, description="relative tolerance of the reproduced Table 1 DF columns"
    )


# -- the spec's design problem --------------------------------------------------------------------


def structure(spec) -> DelayedOutputStructure:
    m = spec.method
    return DelayedOutputStructure(spec.sample_time, m.h, m.n_delays, m.integrators)


def problem(spec) -> tuple[DelayedOutputProblem, str]:
    """The design problem of a spec and why its spectral-radius bound has the value it has."""
    m = spec.method
    plant = spec.plant.build()
    n = plant.n_states
    Q = as_matrix(m.Q, "method.Q", (n + m.integrators, n + m.integrators))
    if m.max_spectral_radius is not None:
        rmax, why = m.max_spectral_radius, "method.max_spectral_radius from the spec"
    else:
        rmax, why = default_max_spectral_radius(spec.sample_time, spec.requirements.settling_time)
    return DelayedOutputProblem(plant, structure(spec), Q, m.R, m.initial_condition, rmax), why


def control_law(spec) -> str:
    """The law the gains belong to, written out for the spec's structure and units."""
    s = structure(spec)
    names = s.gain_names
    d = s.n_delays
    y_terms = [f"{names[0]} y(k)"] + [f"{names[i]} y(k-{i * s.h})" for i in range(1, d + 1)]
    xi = [f"{names[d + 1 + j]} xi{j + 1}(k)" for j in range(s.n_integrators)]
    m = s.n_integrators
    upd = [f"xi{j + 1}(k+1) = xi{j + 1}(k) + T xi{j + 2}(k)" for j in range(m - 1)]
    upd.append(f"xi{m}(k+1) = xi{m}(k) + T (y(k) - r(k))")
    u_unit, y_unit = spec.plant.io_units()
    return (
        f"u(k) = -({' + '.join(y_terms + xi)}); " + "; ".join(upd) + f"; T = {s.T:g} s; "
        f"y and r in {y_unit}, u in {u_unit}; u(k) is held from kT "
        f"(plus any computational delay) to (k+1)T; y(k-i) are past samples, y(k-i) = y(0) before the start"
    )


def controller_from(spec, gains: dict[str, float]) -> DelayedOutputController:
    try:
        return DelayedOutputController.from_dict(structure(spec), gains)
    except KeyError as exc:
        raise InputError("gains", f"{exc.args[0]} for the spec's controller structure") from None


def linear_requirements(spec, prob: DelayedOutputProblem, K) -> tuple[dict, dict]:
    """Step requirements evaluated on the linear sampled closed loop (at the sample instants)."""
    from servosynth.verification.checks import step_metrics

    T = spec.sample_time
    horizon = max(30.0, 6.0 * (spec.requirements.settling_time or 5.0))
    n = int(math.ceil(horizon / T))
    y = prob.loop.step_response(K, n)
    sm = step_metrics(np.arange(n) * T, y, 1.0)
    metrics = {"overshoot": float(sm.overshoot), "settling_time": float(sm.settling_time)}
    r = spec.requirements
    req = {
        name: Requirement.upper(metrics[name], getattr(r, name), "linear sampled loop")
        for name in ("settling_time", "overshoot")
        if getattr(r, name) is not None
    }
    return req, metrics


def evaluate_gains(spec, gains: dict[str, float]) -> dict:
    """Cost, spectral radius and linear step metrics of given gains under this spec's problem."""
    prob, _ = problem(spec)
    c = controller_from(spec, gains)
    req, metrics = linear_requirements(spec, prob, c.gains)
    return {
        "gains": c.gains_dict(),
        "cost": prob.cost(c.gains),
        "spectral_radius": prob.loop.spectral_radius(c.gains),
        "linear_step": metrics,
        "requirements": {k: r.to_json() for k, r in req.items()},
    }


def simulate_loop(spec, controller, reference, *, plant=None, **kw):
    """The spec's nonlinear sampled-data loop (its verification section's signal chain), on ``plant``
    (default the spec's own)."""
    from servosynth.verification.sampled import simulate

    v = spec.verification
    loop = kw.pop("loop", v.loop_options())
    plant = spec.plant.build() if plant is None else plant
    return simulate(plant, controller, reference, v.t_final, loop=loop, **kw)


_DESIGN_REQUIREMENTS = (
    "overshoot",
    "settling_time",
    "max_sensitivity",
    "min_gain_margin_db",
    "min_phase_margin_deg",
)
# robust plant reports name margin checks by the quantity; the spec names them by the requirement
_SPEC_NAME = {
    "sensitivity_peak": "max_sensitivity",
    "gain_margin_db": "min_gain_margin_db",
    "phase_margin_deg": "min_phase_margin_deg",
}


def designs_for_requirements(spec) -> bool:
    """Whether synth solves the requirement-constrained (robust) problem rather than the plain LQ one."""
    m, r = spec.method, spec.requirements
    asked = m.requirements_as_constraints and any(getattr(r, k) is not None for k in _DESIGN_REQUIREMENTS)
    return bool(m.plant_set is not None or m.max_limit_cycle_amplitude is not None or m.pareto or asked)


def plant_set(spec):
    """The spec's :class:`~servosynth.synthesis.robust.PlantSet` (the nominal plant alone without one)."""
    from servosynth.synthesis.robust import PlantSet, plant_set_from_dict

    plant = spec.plant.build()
    if spec.method.plant_set is None:
        return PlantSet((plant,), ("nominal",), ({},), 0)
    params = {p.name: p.value for p in spec.plant.parameters()}

    def build(**values):
        return spec.plant.with_parameters(**values).build()

    try:
        return plant_set_from_dict(
            spec.method.plant_set.section(), base=plant, build=build, parameters=params
        )
    except ValueError as exc:
        raise InputError("method.plant_set", str(exc)) from None


def robust_problem(spec):
    """The requirement-constrained problem of a spec over its plant set."""
    from servosynth.synthesis.robust import Requirements as DesignRequirements
    from servosynth.synthesis.robust import RobustDelayedOutputProblem

    m, r = spec.method, spec.requirements
    prob, why = problem(spec)
    on = m.requirements_as_constraints
    req = DesignRequirements(
        overshoot=r.overshoot if on else None,
        settling_time=r.settling_time if on else None,
        max_spectral_radius=prob.max_spectral_radius,
        max_limit_cycle_amplitude=m.max_limit_cycle_amplitude,
        limit_cycle_cut=m.limit_cycle_element,
        max_sensitivity=r.max_sensitivity if on else None,
        min_gain_margin_db=r.min_gain_margin_db if on else None,
        min_phase_margin_deg=r.min_phase_margin_deg if on else None,
    )
    try:
        rp = RobustDelayedOutputProblem(
            plant_set(spec), prob.structure, prob.Q, m.R, m.initial_condition, req, m.objective
        )
    except ValueError as exc:
        raise InputError("method", str(exc)) from None
    return rp, why


def _prediction_agreement(predicted: list[dict], simulated, t_final: float, tail_fraction: float) -> str:
    """What to make of a stable predicted cycle the simulated tail does not show (empty otherwise)."""
    stable = [p for p in predicted if p["stable"]]
    if not stable or simulated.present:
        return ""
    p = min(stable, key=lambda p: p["omega"])
    period = 2 * np.pi / p["omega"]
    tail_s = t_final * tail_fraction
    if period > tail_s / 2:  # the tail must hold two periods for the detector to see one
        return (
            f"the stable cycle predicted at {p['element']} ({period:.3g} s period) cannot show in the "
            f"{tail_s:.3g} s tail the simulation checks; raise verification.t_final to "
            f"{2 * period / tail_fraction:.3g} s to test it"
        )
    return (
        f"the stable cycle predicted at {p['element']} ({period:.3g} s period) does not appear in the "
        "simulated tail: the describing function assumes a sinusoidal slip that never sticks, and the "
        "simulated friction sticks"
    )


def _structure_json(s: DelayedOutputStructure) -> dict:
    return {
        "T": s.T,
        "h": s.h,
        "n_delays": s.n_delays,
        "integrators": s.n_integrators,
        "delays_samples": list(s.delays),
    }


@dataclass(frozen=True)
class _Report:
    label: str
    requirements: dict


def worst_requirements(reports, spec_names=_SPEC_NAME) -> dict:
    """Each requirement at its worst plant of a plant set (passed only when it holds at every plant)."""
    out = {}
    names = dict.fromkeys(k for rep in reports for k in rep.requirements)
    for k in names:
        checks = [(rep.label, rep.requirements[k]) for rep in reports if k in rep.requirements]
        lower = checks[0][1].kind == "min"
        label, worst = (min if lower else max)(checks, key=lambda lc: lc[1].value)
        where = f"worst of {len(checks)} plants: {label}" if len(checks) > 1 else "linear sampled loop"
        out[spec_names.get(k, k)] = Requirement(
            float(worst.value),
            float(worst.limit),
            all(c.passed for _, c in checks),
            where + (" (a lower limit)" if lower else ""),
        )
    return out


class DelayedOutputLQ(Method):
    kind = "delayed_output_lq"
    title = "delayed-output digital tracking with error integrators (Kim)"
    Spec = DelayedOutputLQSpec
    Paper = DelayedOutputPaper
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
    actions = {"tune-limit-cycle": "tune_limit_cycle"}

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
        Q = as_matrix(m.Q, "method.Q", (n + m.integrators, n + m.integrators))
        check_psd(Q, "method.Q")
        v = spec.verification
        if not v.computational_delay < spec.sample_time:
            raise ValueError(
                f"verification.computational_delay: must be below sample_time ({spec.sample_time:g} s), "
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
        if v.t_final < 2 * spec.sample_time:
            raise ValueError(
                f"verification.t_final: must span at least two samples ({2 * spec.sample_time:g} s), "
                f"got {v.t_final:g} s"
            )
        prob, _ = problem(spec)
        loop = prob.loop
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
                        f"at T = {spec.sample_time:g} s"
                    )
        names = self.gain_names(spec)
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

    def gain_names(self, spec) -> tuple[str, ...]:
        return structure(spec).gain_names

    def controller(self, spec, gains):
        return controller_from(spec, gains)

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
    def synth(self, spec) -> DesignResult:
        t0 = time.perf_counter()
        if designs_for_requirements(spec):
            return self._synth_robust(spec, t0)
        prob, why = problem(spec)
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
        req, metrics = linear_requirements(spec, prob, res.controller.gains)
        extra = {
            "structure": _structure_json(prob.structure),
            "initial_condition": res.initial_condition,
            "max_spectral_radius": res.max_spectral_radius,
            "max_spectral_radius_reason": why,
            "constraint_active": res.constraint_active,
            "solver": {
                "name": "ipopt",
                "status": res.status,
                "iterations": res.iterations,
                "gradient_norm": res.gradient_norm,
                "lagrangian_gradient_norm": res.lagrangian_gradient_norm,
                "n_starts": res.n_starts,
                "n_converged": res.n_converged,
                "wall_time_s": res.wall_time_s,
            },
            "linear_step": metrics,
        }
        if spec.paper is not None and spec.paper.gains:
            extra["paper"] = evaluate_gains(spec, spec.paper.gains)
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
        return DesignResult(
            method=self.kind,
            gains=res.gains,
            status=res.status,
            outcome=outcome,
            success=res.success,
            cost=res.cost,
            spectral_radius=res.spectral_radius,
            spectral_radius_meaning=SPECTRAL_RADIUS_MEANING,
            requirements=req,
            control_law=control_law(spec),
            timings_s={"solve": res.wall_time_s, "total": time.perf_counter() - t0},
            failure=failure,
            extra=extra,
        )

    def _synth_robust(self, spec, t0) -> DesignResult:
        """The requirement-constrained design over the plant set (the nominal plant alone without one)."""
        from servosynth.synthesis.robust import ACTIVE_TOL

        m = spec.method
        rp, why = robust_problem(spec)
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
        d = res.as_dict()
        nominal = res.plants[rp.plant_set.nominal]
        prob = rp.members[rp.plant_set.nominal]
        _, metrics = linear_requirements(spec, prob, res.controller.gains)
        req = worst_requirements(res.plants)
        converged = res.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        if not converged:
            outcome = Outcome.SOLVER_FAILED
            failure = f"IPOPT did not converge ({res.status}); best point kept for inspection, not a design"
        elif not res.feasible:
            outcome, failure = Outcome.REQUIREMENT_FAILED, res.verdict
        else:
            outcome, failure = Outcome.OK, None
        extra = {
            "structure": _structure_json(rp.structure),
            "initial_condition": m.initial_condition,
            "max_spectral_radius": rp.rmax,
            "max_spectral_radius_reason": why,
            "constraint_active": max(p.spectral_radius for p in res.plants) >= rp.rmax * (1 - ACTIVE_TOL),
            "solver": d["solver"],
            "linear_step": metrics,
            "objective": res.objective,
            "worst_plant": res.worst_plant,
            "feasible": res.feasible,
            "compromise": res.compromise,
            "verdict": res.verdict,
            "binding": d["binding"],
            "plant_set": d["plant_set"],
            "nominal_plant": nominal.label,
        }
        if front is not None:
            extra["pareto"] = front.table()
            if front.note:
                extra["pareto_note"] = front.note
        if spec.paper is not None and spec.paper.gains:
            extra["paper"] = evaluate_gains(spec, spec.paper.gains)
        spread = "largest over the plant set" if len(res.plants) > 1 else "the nominal plant"
        return DesignResult(
            method=self.kind,
            gains=res.gains,
            status=res.status,
            outcome=outcome,
            success=converged,
            cost=res.objective_value,
            spectral_radius=max(p.spectral_radius for p in res.plants),
            spectral_radius_meaning=f"{SPECTRAL_RADIUS_MEANING} ({spread})",
            requirements=req,
            control_law=control_law(spec),
            timings_s={"solve": res.wall_time_s, "total": time.perf_counter() - t0},
            failure=failure,
            extra=extra,
        )

    def summary(self, design: DesignResult) -> str:
        r = design.to_json()
        lines = [f"method: {self.kind}   initial condition: {r['initial_condition']}"]
        paper = r.get("paper", {}).get("gains", {})
        lines.append(f"  {'gain':<6}{'servosynth':>14}" + (f"{'paper':>12}" if paper else ""))
        for k, v in r["gains"].items():
            lines.append(f"  {k:<6}{v:>14.5g}" + (f"{paper[k]:>12.5g}" if paper else ""))
        p = r.get("paper", {})

        def row(label, ours, theirs, fmt="{:.6g}"):
            s = f"  {label:<22}{fmt.format(ours):>14}"
            if theirs is not None:
                s += f"{fmt.format(theirs):>12}"
            return s

        lines.append(row("cost J", r["cost"], p.get("cost")))
        lines.append(
            row("spectral radius", r["spectral_radius"], p.get("spectral_radius"))
            + f"   (bound {r['max_spectral_radius']:.4g}"
            + (", active)" if r["constraint_active"] else ")")
        )
        for name, q in r["requirements"].items():
            theirs = p.get("requirements", {}).get(name, {}).get("value")
            verdict = "pass" if q["pass"] else "FAIL"
            lines.append(row(name, q["value"], theirs) + f"   limit {q['limit']:g}: {verdict}")
        s = r["solver"]
        lines.append(
            f"  solver: {s['status']} after {s['iterations']} iterations, |grad L| = "
            f"{s['lagrangian_gradient_norm']:.2e}, {s['n_converged']}/{s['n_starts']} starts converged, "
            f"{s['wall_time_s']:.2f} s"
        )
        members = r.get("plant_set") or []
        if len(members) > 1:
            lines.append(f"  plant set ({r['objective']} cost; worst: {r['worst_plant']}):")
            for p in members:
                lc = (p.get("predicted_limit_cycle") or {}).get("M1")
                fails = [k for k, q in p["requirements"].items() if not q["pass"]]
                lines.append(
                    f"    {p['label']:<36} J {p['cost']:<10.5g} rho {p['spectral_radius']:.4f}  "
                    f"M1 {'—' if lc is None else f'{lc:.3g}'}  "
                    + ("FAIL " + ", ".join(fails) if fails else "pass")
                )
        if r.get("verdict"):
            lines.append(f"  verdict: {r['verdict']}")
        for row in r.get("pareto") or []:
            bound = "—" if row["M1_bound"] is None else f"{row['M1_bound']:.4g}"
            lines.append(
                f"  pareto: M1 bound {bound:<10} cost {row['objective_value']:<10.5g} worst M1 "
                f"{row['worst_M1']:.4g} ({row['status']})"
            )
        if r.get("pareto_note"):
            lines.append(f"  pareto: {r['pareto_note']}")
        lines.append(f"  control law: {r['control_law']}")
        return "\n".join(lines)

    # -- verify -----------------------------------------------------------------------------------
    def _loop_checks(self, spec, c, plant=None):
        """Step and ramp runs of the nonlinear loop and what verify and sweeps read from them."""
        from servosynth.verification import checks
        from servosynth.verification.references import Ramp, Step

        v = spec.verification
        step = simulate_loop(spec, c, Step(v.step), plant=plant)
        ramp = simulate_loop(spec, c, Ramp(v.ramp_slope), plant=plant)
        return {
            "step": step,
            "ramp": ramp,
            "metrics": checks.step_metrics(step.t, step.y, v.step),
            "stability": checks.is_stable(step),
            "limit_cycle": checks.detect_limit_cycle(step.t, step.y, tail_fraction=v.tail_fraction),
            "sse_step": checks.steady_state_error(step, tail=v.tail_fraction),
            "sse_ramp": checks.steady_state_error(ramp, tail=v.tail_fraction),
            "effort": checks.peak_effort(step),
        }

    def _nonlinear_requirements(self, spec, c, x, rho) -> dict:
        req = spec.requirements
        sm, lc = x["metrics"], x["limit_cycle"]
        out = {"stable": Requirement(rho, 1.0, bool(x["stability"].stable and rho < 1.0), "spectral radius")}
        measured = {
            "settling_time": sm.settling_time,
            "overshoot": sm.overshoot,
            "steady_state_error": max(abs(x["sse_step"].mean), abs(x["sse_ramp"].mean)),
            "limit_cycle_amplitude": lc.amplitude if lc.present else 0.0,
            "peak_effort": x["effort"].value,
        }
        for name, value in measured.items():
            limit = getattr(req, name)
            if limit is not None:
                out[name] = Requirement.upper(value, limit)
        return out

    def verify(self, spec, gains) -> VerificationResult:
        """Step and ramp on the nonlinear sampled-data loop at every plant of the set (the worst reported);
        limit cycles predicted per friction element at the nominal plant."""
        from servosynth.synthesis.describing_function import predict_limit_cycles

        t0 = time.perf_counter()
        v = spec.verification
        c = controller_from(spec, gains)
        plants = plant_set(spec)
        plant = plants.plants[plants.nominal]
        with np.errstate(all="ignore"):  # an unstable loop overflows: reported below, not warned
            x = self._loop_checks(spec, c, plant)
        sm, lc = x["metrics"], x["limit_cycle"]
        predicted = []
        if plant.friction and v.friction:
            for fe in plant.friction:
                predicted += [p.as_dict() for p in predict_limit_cycles(plant, c, cut=fe.name)]
        prob, _ = problem(spec)
        requirements = self._nonlinear_requirements(spec, c, x, prob.loop.spectral_radius(c.gains))
        members = []
        if len(plants) > 1:
            from servosynth.synthesis.delayed_output_lq import DelayedOutputProblem
            from servosynth.synthesis.robust import RequirementCheck

            reports = []
            for label, par, p in zip(plants.labels, plants.parameters, plants.plants, strict=True):
                with np.errstate(all="ignore"):
                    xp = x if p is plant else self._loop_checks(spec, c, p)
                rho = DelayedOutputProblem(p, prob.structure, prob.Q, prob.R).loop.spectral_radius(c.gains)
                reqs = self._nonlinear_requirements(spec, c, xp, rho)
                lcp = xp["limit_cycle"]
                members.append(
                    {
                        "label": label,
                        "parameters": dict(par),
                        "requirements": {k: q.to_json() for k, q in reqs.items()},
                        "limit_cycle": {
                            "present": bool(lcp.present),
                            "amplitude": float(lcp.amplitude) if lcp.present else 0.0,
                            "omega": float(lcp.omega) if lcp.present else None,
                        },
                    }
                )
                checks = {k: RequirementCheck(q.value, q.limit, q.passed) for k, q in reqs.items()}
                reports.append(_Report(label, checks))
            requirements = worst_requirements(reports, {})
        step, ramp = x["step"], x["ramp"]
        agreement = _prediction_agreement(predicted, lc, v.t_final, v.tail_fraction)
        return VerificationResult(
            method=self.kind,
            gains=c.gains_dict(),
            requirements=requirements,
            timings_s={
                "simulation": step.stats.wall_time_s + ramp.stats.wall_time_s,
                "total": time.perf_counter() - t0,
            },
            extra={
                **({"plant_set": members, "nominal_plant": plants.labels[plants.nominal]} if members else {}),
                "units": dict(
                    zip(("input", "output"), spec.plant.io_units(), strict=True),
                    force=spec.plant.force_unit(),
                ),
                "limit_cycle": {
                    "predicted": predicted,
                    "simulated": {
                        "present": bool(lc.present),
                        "amplitude": float(lc.amplitude) if lc.present else 0.0,
                        "omega": float(lc.omega) if lc.present else None,
                    },
                    "agreement": agreement,
                },
                "steady_state_error": {"step": float(x["sse_step"].mean), "ramp": float(x["sse_ramp"].mean)},
                "step": {
                    "amplitude": v.step,
                    "overshoot": sm.overshoot,
                    "settling_time": sm.settling_time,
                    "peak_effort": x["effort"].value,
                },
                "simulation": {
                    "solver": step.stats.solver,
                    "t_final": v.t_final,
                    "friction": v.friction,
                    "n_friction_events": step.stats.n_friction_events,
                    "diverged": bool(not np.all(np.isfinite(step.y)) or not np.all(np.isfinite(ramp.y))),
                    "wall_time_s": step.stats.wall_time_s + ramp.stats.wall_time_s,
                },
            },
        )

    def verify_summary(self, result: VerificationResult) -> str:
        r = result.to_json()
        lines = ["requirement            value        limit   verdict"]
        for k, q in r["requirements"].items():
            lines.append(
                f"  {k:<20}{q['value']:>10.4g}{q['limit']:>12.4g}   {'pass' if q['pass'] else 'FAIL'}"
            )
        sim = r["limit_cycle"]["simulated"]
        for p in r["limit_cycle"]["predicted"]:
            amp = (
                f"M {p['M_volts']:.3g} motor V"
                if p["M_volts"] is not None and np.isfinite(p["M_volts"])
                else (f"M {p['M']:.3g} {r.get('units', {}).get('force', 'N·m')}")
            )
            lines.append(
                f"  predicted limit cycle ({p['element']} friction): omega {p['omega']:.3g} rad/s, {amp}, "
                f"M1 {p['M1']:.3g} ({'stable' if p['stable'] else 'unstable'})"
            )
        if sim["present"]:
            lines.append(
                f"  simulated limit cycle: amplitude {sim['amplitude']:.3g} at {sim['omega']:.3g} rad/s"
            )
        elif r["simulation"].get("diverged"):
            lines.append("  simulated loop: diverged (no limit cycle to detect)")
        else:
            lines.append("  simulated limit cycle: none (tail at rest)")
        if r["limit_cycle"].get("agreement"):
            lines.append(f"  note: {r['limit_cycle']['agreement']}")
        e = r["steady_state_error"]
        lines.append(f"  steady-state error: step {e['step']:.3g}, ramp {e['ramp']:.3g}")
        lines.append("verdict: " + ("all requirements hold" if r["passed"] else "requirements fail"))
        return "\n".join(lines)

    def evaluate_point(self, spec, gains, options) -> dict:
        c = controller_from(spec, gains)
        rho = problem(spec)[0].loop.spectral_radius(c.gains)
        x = self._loop_checks(spec, c)
        if not x["stability"].finite:
            return {
                "stable": False,
                **dict.fromkeys(
                    ("limit_cycle_amplitude", "steady_state_error", "overshoot", "peak_effort"), float("nan")
                ),
            }
        lc = x["limit_cycle"]
        return {
            "stable": bool(x["stability"].stable and rho < 1.0),
            "limit_cycle_amplitude": float(lc.amplitude) if lc.present else 0.0,
            "steady_state_error": abs(float(x["sse_step"].mean)),
            "overshoot": float(x["metrics"].overshoot),
            "peak_effort": float(x["effort"].value),
        }

    # -- tune-limit-cycle: section IV's readjustment, automated ---------------------------------------
    def tune_limit_cycle(self, spec, gains) -> dict:
        from servosynth.verification.tuning import readjust_gains

        c = controller_from(spec, gains)
        prob, why = problem(spec)
        if not prob.plant.friction:
            raise InputError("plant", "has no friction element, so there is no limit cycle to shrink")
        r = spec.requirements
        res = readjust_gains(
            prob.plant,
            c,
            max_spectral_radius=prob.max_spectral_radius,
            overshoot_max=r.overshoot if r.overshoot is not None else 0.2,
            settling_time_max=r.settling_time if r.settling_time is not None else 5.0,
            step_amplitude=spec.verification.step,
        )

        def lc(x):
            if x is None:
                return None
            return {"present": bool(x.present), "amplitude": float(x.amplitude) if x.present else 0.0}

        def linear(m):
            return {
                "spectral_radius": m.spectral_radius,
                "overshoot": m.overshoot,
                "settling_time": m.settling_time,
            }

        worst = res.after.prediction or res.before.prediction
        out = {
            "method": self.kind,
            "gains": res.gains,
            "initial_gains": res.initial_gains,
            "free": list(res.free),
            "status": res.status,
            "success": res.success,
            "iterations": res.iterations,
            "n_evaluations": res.n_evaluations,
            "active_constraints": list(res.active_constraints),
            "max_spectral_radius": res.max_spectral_radius,
            "max_spectral_radius_reason": why,
            "friction_element": worst.element if worst is not None else None,
            "predicted_M1": {"before": res.predicted_before, "after": res.predicted_after},
            "simulated": {"before": lc(res.simulated_before), "after": lc(res.simulated_after)},
            "linear": {"before": linear(res.before), "after": linear(res.after)},
            "control_law": control_law(spec),
            "timings_s": {"total": res.wall_time_s},
            "wall_time_s": res.wall_time_s,
        }
        table1 = spec.paper.table1 if spec.paper is not None else {}
        if "L3" in table1:
            from servosynth.verification.tuning import evaluate_gains as tuning_eval
            from servosynth.verification.tuning import simulated_limit_cycle

            l3 = DelayedOutputController.from_dict(prob.structure, table1["L3"].gains)
            m3 = tuning_eval(prob.plant, l3)
            s3 = simulated_limit_cycle(prob.plant, l3, step_amplitude=spec.verification.step)
            out["paper_L3"] = {
                "gains": l3.gains_dict(),
                "predicted_M1": m3.M1,
                "simulated": lc(s3),
                **linear(m3),
            }
        return out

    def tune_limit_cycle_summary(self, result: dict) -> str:
        lines = [f"readjusted gains ({result['status']}, {result['iterations']} iterations):"]
        l3 = result.get("paper_L3", {}).get("gains", {})
        for k, v in result["gains"].items():
            lines.append(
                f"  {k:<4}{result['initial_gains'][k]:>10.4g} -> {v:<10.4g}"
                + (f"  paper L3 {l3[k]:.4g}" if l3 else "")
            )
        p, s = result["predicted_M1"], result["simulated"]
        where = f" ({result['friction_element']} friction)" if result["friction_element"] else ""
        lines.append(f"  predicted M1{where}: {p['before']:.3g} -> {p['after']:.3g}")
        if s["before"] is not None:
            lines.append(
                f"  simulated amplitude: {s['before']['amplitude']:.3g} -> {s['after']['amplitude']:.3g}"
            )
        if l3:
            q = result["paper_L3"]
            lines.append(
                f"  paper L3: predicted M1 {q['predicted_M1']:.3g}, "
                f"simulated {q['simulated']['amplitude']:.3g}"
            )
        lines.append("  active constraints: " + (", ".join(result["active_constraints"]) or "none"))
        return "\n".join(lines)

    # -- report -----------------------------------------------------------------------------------
    def report_sections(self, spec, design, ctx) -> list:
        return _report_sections(self, spec, design, ctx)

    def paper_rows(self, spec, design, ctx) -> list:
        return _paper_rows(spec, design, ctx)


# -- report sections ------------------------------------------------------------------------------


def _report_sections(method, spec, design, ctx) -> list:
    import matplotlib.pyplot as plt

    from servosynth.blocks import Figure, Section, bode, fig_png, requirements_table, ss_tf, table
    from servosynth.synthesis.describing_function import predict_limit_cycles
    from servosynth.verification.references import Step
    from servosynth.verification.tuning import simulated_limit_cycle

    plant = spec.plant.build()
    u_unit, y_unit = spec.plant.io_units()
    prob, why = problem(spec)
    r = design.to_json()
    c = controller_from(spec, design.gains)
    out = []

    poles = np.linalg.eigvals(plant.A)
    w = np.geomspace(1e-1, 0.999 * np.pi / spec.sample_time * 10, 400)
    friction = ", ".join(f"{f.name} {f.level:.4g} N·m" for f in plant.friction) or "none"
    out.append(
        Section(
            "Plant",
            (
                f"{spec.plant.model}: {plant.n_states} states, input in {u_unit}, output in "
                f"{y_unit}; Coulomb friction elements: {friction}.",
                table(
                    ("pole", "real (1/s)", "imag (rad/s)"),
                    [(i + 1, p.real, p.imag) for i, p in enumerate(poles)],
                ),
                Figure(
                    fig_png(
                        bode([("G(s) = C (sI − A)⁻¹ B", ss_tf(plant.A, plant.B, plant.C))], w, "Plant u → y")
                    ),
                    "Plant frequency response",
                ),
            ),
        )
    )

    paper_gains = (spec.paper.gains if spec.paper is not None else None) or {}
    pe = r.get("paper", {})
    s = r.get("solver", {})
    header = ("quantity", "servosynth") + (("paper's gains under the same cost",) if paper_gains else ())
    rows = [(k, v, paper_gains.get(k)) for k, v in r["gains"].items()]
    rows += [
        (
            "cost J = sum z'Wz (Kim eq 8)" if paper_gains else "cost J = sum z'Wz",
            r.get("cost"),
            pe.get("cost"),
        ),
        ("spectral radius", r.get("spectral_radius"), pe.get("spectral_radius")),
    ]
    if not paper_gains:
        rows = [row[:2] for row in rows]
    out.append(
        Section(
            "Design result",
            (
                table(header, rows),
                table(
                    (
                        "solver",
                        "status",
                        "iterations",
                        "|∇L|",
                        "starts converged",
                        "wall time (s)",
                        "ρ bound",
                        "bound active",
                        "initial condition",
                    ),
                    [
                        (
                            s.get("name", "—"),
                            r.get("status"),
                            s.get("iterations"),
                            s.get("lagrangian_gradient_norm"),
                            f"{s.get('n_converged', '—')}/{s.get('n_starts', '—')}",
                            s.get("wall_time_s"),
                            r.get("max_spectral_radius"),
                            r.get("constraint_active"),
                            r.get("initial_condition"),
                        )
                    ],
                ),
                f"Outcome: {r['outcome']}" + (f" ({r['failure']})" if r.get("failure") else "") + ".",
                f"Spectral-radius bound: {r.get('max_spectral_radius_reason', why)}.",
                f"Control law: {r['control_law']}",
            ),
        )
    )

    members = r.get("plant_set") or []
    if len(members) > 1 or r.get("pareto"):
        out.append(_plant_set_section(r, y_unit))

    v = spec.verification
    ver = method.verify(spec, design.gains).to_json()
    ctx["verify"] = ver
    out.append(
        Section(
            "Requirement checklist",
            (
                requirements_table(
                    [
                        ("linear sampled loop (synth)", r.get("requirements")),
                        ("nonlinear sampled-data loop (verify)", ver.get("requirements")),
                    ]
                ),
            ),
        )
    )

    n = int(math.ceil(v.t_final / spec.sample_time))
    y_lin = prob.loop.step_response(c.gains, n + 1) * v.step
    t_lin = np.arange(n + 1) * spec.sample_time
    loop = v.loop_options()
    nl = simulate_loop(spec, c, Step(v.step), output_dt=spec.sample_time / 4)
    nf = simulate_loop(
        spec, c, Step(v.step), loop=loop.replace(friction=False), output_dt=spec.sample_time / 4
    )
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.step(t_lin, y_lin, where="post", label="linear sampled loop (at kT)", lw=1)
    a1.plot(nf.t, nf.y, label="continuous plant, ZOH, no friction", lw=1)
    a1.plot(nl.t, nl.y, label="continuous plant, ZOH, sticking friction", lw=1)
    a1.axhline(v.step, color="k", ls=":", lw=0.8)
    a1.set_ylabel(f"y ({y_unit})")
    a1.legend(fontsize=7)
    a1.set_title(f"{v.step:g} {y_unit} step")
    a2.step(nl.t, nl.u, where="post", lw=0.8, label="u with friction")
    a2.step(nf.t, nf.u, where="post", lw=0.8, label="u without friction")
    a2.set_xlabel("t (s)")
    a2.set_ylabel(f"u ({u_unit})")
    a2.legend(fontsize=7)
    st, e = ver.get("step", {}), ver.get("steady_state_error", {})
    out.append(
        Section(
            "Linear versus nonlinear sampled-data responses",
            (
                Figure(
                    fig_png(fig),
                    "Step response: linear sampled loop, and the continuous plant with/without friction",
                ),
                table(
                    ("scenario", "overshoot", "settling time (s)", "peak effort", "steady-state error"),
                    [
                        (
                            "nonlinear step",
                            st.get("overshoot"),
                            st.get("settling_time"),
                            st.get("peak_effort"),
                            e.get("step"),
                        ),
                        ("nonlinear ramp", None, None, None, e.get("ramp")),
                        (
                            "linear step",
                            r.get("linear_step", {}).get("overshoot"),
                            r.get("linear_step", {}).get("settling_time"),
                            None,
                            None,
                        ),
                    ],
                ),
                f"Simulator: {ver.get('simulation', {}).get('solver', '—')}, "
                f"{ver.get('simulation', {}).get('n_friction_events', '—')} friction events.",
            ),
        )
    )

    if plant.friction:
        blocks = []
        sim = ver["limit_cycle"]["simulated"]
        rows = []
        for fe in plant.friction:
            an = predict_limit_cycles(plant, c, cut=fe.name)
            blocks.append(
                Figure(fig_png(an.plot()), f"Describing-function loci, loop cut at the {fe.name} friction")
            )
            rows += [
                (
                    fe.name,
                    p.omega,
                    p.M,
                    p.M_volts if np.isfinite(p.M_volts) else None,
                    p.M1,
                    "stable" if p.stable else "unstable",
                )
                for p in an
            ] or [(fe.name, None, None, None, 0.0, "no intersection")]
        rows.append(
            (
                "simulated (every friction element)" if len(plant.friction) > 1 else "simulated",
                sim.get("omega"),
                None,
                None,
                sim.get("amplitude") if sim.get("present") else 0.0,
                "present" if sim.get("present") else "none",
            )
        )
        blocks.append(
            table(
                (
                    "limit cycle at",
                    "ω (rad/s)",
                    "M (N·m)",
                    "M (motor V)",
                    f"M1 ({y_unit})",
                    "kind",
                ),
                rows,
            )
        )
        table1 = spec.paper.table1 if spec.paper is not None else {}
        t1rows = []
        for name, entry in table1.items():
            cl = DelayedOutputController.from_dict(prob.structure, entry.gains)
            pr = predict_limit_cycles(plant, cl, cut=spec.paper.friction_element).stable
            p = max(pr, key=lambda q: q.M1) if pr else None
            lc = simulated_limit_cycle(plant, cl, step_amplitude=v.step)
            t1rows.append((name, entry, p, lc))
        if t1rows:
            df = "{0.omega} / {0.M_volts} / {0.M1}"
            blocks.append(
                table(
                    (
                        "gains",
                        "DF ω",
                        "DF M (V)",
                        "DF M1",
                        "paper DF ω / M / M1",
                        "simulated M1",
                        "simulated ω",
                        "paper measured M1",
                    ),
                    [
                        (
                            nm,
                            p and p.omega,
                            p and p.M_volts,
                            p and p.M1,
                            df.format(en.describing_function),
                            lc.amplitude if lc.present else 0.0,
                            lc.omega if lc.present else None,
                            en.actual_system.M1 if en.actual_system else None,
                        )
                        for nm, en, p, lc in t1rows
                    ],
                    "Table 1 of the paper: the gain sets through our describing function and simulator",
                )
            )
        ctx["table1"] = t1rows
        out.append(Section("Describing function and limit cycles", tuple(blocks)))
    return out


def _plant_set_section(r: dict, y_unit: str):
    import matplotlib.pyplot as plt

    from servosynth.blocks import Figure, Section, fig_png, table

    members = r.get("plant_set") or []
    names = list(dict.fromkeys(k for p in members for k in p["requirements"]))
    rows = []
    for p in members:
        lc = (p.get("predicted_limit_cycle") or {}).get("M1")
        q = p["requirements"]
        rows.append(
            (
                p["label"],
                p["cost"],
                p["spectral_radius"],
                lc,
                *[
                    ("pass" if q[k]["pass"] else "FAIL") + f" ({q[k]['value']:.4g})" if k in q else "—"
                    for k in names
                ],
            )
        )
    blocks = [
        f"Objective: the {r.get('objective')} cost over {len(members)} plants; "
        f"worst plant {r.get('worst_plant')}. "
        f"Verdict: {r.get('verdict')}.",
        table(
            ("plant", "cost J", "spectral radius", f"predicted M1 ({y_unit})", *names),
            rows,
            "every plant of the set at the design's gains (linear sampled loop, describing function)",
        ),
    ]
    if r.get("binding"):
        blocks.append(
            table(
                ("binding requirement", "plant", "multiplier", "where"),
                [(b["requirement"], b["plant"], b["multiplier"], b["where"]) for b in r["binding"]],
            )
        )
    front = r.get("pareto") or []
    if r.get("pareto_note"):
        blocks.append(f"Pareto front: {r['pareto_note']}.")
    if front:
        ok = [p for p in front if p["success"]]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot([p["worst_M1"] for p in ok], [p["objective_value"] for p in ok], "o-")
        ax.set_xlabel(f"worst predicted limit-cycle amplitude M1 ({y_unit})")
        ax.set_ylabel("cost J")
        ax.set_yscale("log")
        ax.set_title("Pareto front: cost against predicted limit cycle")
        blocks.append(
            Figure(fig_png(fig), "Pareto front of cost against the predicted limit-cycle amplitude")
        )
        blocks.append(
            table(
                ("M1 bound", "cost", "worst M1", "status", "gains"),
                [
                    (
                        p["M1_bound"],
                        p["objective_value"],
                        p["worst_M1"],
                        p["status"],
                        ", ".join(f"{k} {v:.4g}" for k, v in p["gains"].items()),
                    )
                    for p in front
                ],
            )
        )
    return Section("Plant set and Pareto front", tuple(blocks))


def _paper_rows(spec, design, ctx) -> list:
    from servosynth.blocks import PaperRow, relative_row

    rows = []
    z = spec.paper.eq5
    if z is not None:
        Phi, Gamma = spec.plant.build().discretize(spec.sample_time)
        keep = [j for j in range(Phi.shape[1]) if j + 1 not in z.misprinted_columns]
        dPhi = float(np.max(np.abs(np.asarray(z.Phi)[:, keep] - Phi[:, keep])))
        dGam = float(np.max(np.abs(np.asarray(z.Gamma) - Gamma[:, 0])))
        for what, d in (("Φ (columns not misprinted)", dPhi), ("Γ", dGam)):
            verdict = "pass" if d <= z.tolerance else "FAIL"
            rows.append(
                PaperRow(
                    f"eq (5) {what}: largest |printed − exact ZOH|",
                    0.0,
                    d,
                    f"≤ {z.tolerance:g}",
                    verdict,
                    "exact ZOH of the plant built from the physical parameters",
                )
            )
    tol = spec.paper.describing_function_tolerance
    for name, en, p, lc in ctx.get("table1", []):
        df = en.describing_function
        for key in ("omega", "M_volts", "M1"):
            rows.append(
                relative_row(f"{name} DF {key}", getattr(df, key), getattr(p, key) if p else None, tol)
            )
        if en.actual_system is not None:
            rows.append(
                PaperRow(
                    f"{name} limit cycle on the real joint, M1",
                    en.actual_system.M1,
                    lc.amplitude if lc.present else 0.0,
                    "—",
                    "info",
                    "paper: hardware measurement; servosynth: simulated model",
                )
            )
    for k, v in (spec.paper.gains or {}).items():
        rows.append(
            PaperRow(
                f"eq (11) gain {k}",
                v,
                design.gains.get(k),
                "—",
                "info",
                "not expected to reproduce: eq (11) is not a stationary point of cost (8)",
            )
        )
    return rows
