"""``tune-limit-cycle`` of a ``delayed_output_lq`` design: Kim's section IV readjustment, automated.

y(k)'s gain and the integrators' gains are moved to shrink the predicted limit-cycle amplitude while
the linear loop keeps the spectral-radius bound, the overshoot and the settling time; with the paper's
Table 1, its gain set L3 is evaluated beside ours.
"""

from __future__ import annotations

from servosynth.errors import InputError
from servosynth.methods.delayed_output_lq.problems import control_law, controller, spectral_radius_bound
from servosynth.synthesis.delayed_output import DelayedOutputController


def tune_limit_cycle(spec, law) -> dict:
    """Readjust the gains of ``law`` to shrink the predicted limit cycle (the ``--out`` JSON)."""
    from servosynth.verification.tuning import readjust_gains

    c = controller(law)
    plant = spec.plant.build()
    rmax, why = spectral_radius_bound(spec, law.structure)
    if not plant.friction:
        raise InputError("plant", "has no friction element, so there is no limit cycle to shrink")
    r = spec.requirements
    res = readjust_gains(
        plant,
        c,
        max_spectral_radius=rmax,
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
        "method": law.method,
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
        "control_law": control_law(spec, law.structure),
        "timings_s": {"total": res.wall_time_s},
        "wall_time_s": res.wall_time_s,
    }
    table1 = spec.paper.table1 if spec.paper is not None else {}
    if "L3" in table1:
        from servosynth.verification.tuning import evaluate_gains as tuning_eval
        from servosynth.verification.tuning import simulated_limit_cycle

        l3 = DelayedOutputController.from_dict(law.structure.sampled, table1["L3"].gains)
        m3 = tuning_eval(plant, l3)
        s3 = simulated_limit_cycle(plant, l3, step_amplitude=spec.verification.step)
        out["paper_L3"] = {
            "gains": l3.gains_dict(),
            "predicted_M1": m3.M1,
            "simulated": lc(s3),
            **linear(m3),
        }
    return out


def tune_summary(result: dict) -> str:
    """The table ``tune-limit-cycle`` prints."""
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
            f"  paper L3: predicted M1 {q['predicted_M1']:.3g}, simulated {q['simulated']['amplitude']:.3g}"
        )
    lines.append("  active constraints: " + (", ".join(result["active_constraints"]) or "none"))
    return "\n".join(lines)
