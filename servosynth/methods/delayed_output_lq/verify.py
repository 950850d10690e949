"""The nonlinear sampled-data loop of a ``delayed_output_lq`` design: what ``verify`` and a sweep point check.

Step and ramp runs of the spec's signal chain at the design's structure, at every plant of the set (the
worst reported), against the spec's requirements; limit cycles predicted per friction element at the
nominal plant and set against the simulated tail.
"""

from __future__ import annotations

import time

import numpy as np

from servosynth.methods.delayed_output_lq.problems import (
    LabelledChecks,
    controller,
    plant_set,
    sampled_loop,
    simulate_loop,
    worst_requirements,
)
from servosynth.results import Requirement, VerificationResult


def prediction_agreement(predicted: list[dict], simulated, t_final: float, tail_fraction: float) -> str:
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


def loop_checks(spec, c, plant=None):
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


def nonlinear_requirements(spec, x, rho: float) -> dict:
    """The spec's requirements on one plant's runs (``loop_checks``), ``stable`` always."""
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


def verify_design(spec, law) -> VerificationResult:
    """Step and ramp on the nonlinear sampled-data loop at every plant of the set (the worst reported);
    limit cycles predicted per friction element at the nominal plant."""
    from servosynth.synthesis.describing_function import predict_limit_cycles

    t0 = time.perf_counter()
    v = spec.verification
    c = controller(law)
    plants = plant_set(spec)
    plant = plants.plants[plants.nominal]
    with np.errstate(all="ignore"):  # an unstable loop overflows: reported below, not warned
        x = loop_checks(spec, c, plant)
    sm, lc = x["metrics"], x["limit_cycle"]
    predicted = []
    if plant.friction and v.friction:
        for fe in plant.friction:
            predicted += [p.as_dict() for p in predict_limit_cycles(plant, c, cut=fe.name)]
    rho = sampled_loop(spec.plant.build(), law.structure).spectral_radius(c.gains)
    requirements = nonlinear_requirements(spec, x, rho)
    members = []
    if len(plants) > 1:
        from servosynth.synthesis.plant_set_design import RequirementCheck

        reports = []
        for label, par, p in zip(plants.labels, plants.parameters, plants.plants, strict=True):
            with np.errstate(all="ignore"):
                xp = x if p is plant else loop_checks(spec, c, p)
            rho = sampled_loop(p, law.structure).spectral_radius(c.gains)
            reqs = nonlinear_requirements(spec, xp, rho)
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
            reports.append(LabelledChecks(label, checks))
        requirements = worst_requirements(reports)
    step, ramp = x["step"], x["ramp"]
    agreement = prediction_agreement(predicted, lc, v.t_final, v.tail_fraction)
    return VerificationResult(
        method=law.method,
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


def verification_summary(result: VerificationResult) -> str:
    """The table ``verify`` prints."""
    r = result.to_json()
    lines = ["requirement            value        limit   verdict"]
    for k, q in r["requirements"].items():
        lines.append(f"  {k:<20}{q['value']:>10.4g}{q['limit']:>12.4g}   {'pass' if q['pass'] else 'FAIL'}")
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
        lines.append(f"  simulated limit cycle: amplitude {sim['amplitude']:.3g} at {sim['omega']:.3g} rad/s")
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


def sweep_point(spec, law) -> dict:
    """The :data:`~servosynth.methods.base.METRICS` of one sweep point (the spec has the point applied)."""
    c = controller(law)
    rho = sampled_loop(spec.plant.build(), law.structure).spectral_radius(c.gains)
    x = loop_checks(spec, c)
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
