"""Application layer of the delayed-output LQ tracking design (Kim, flexible joint)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from servosynth.errors import DesignFailure, InputError
from servosynth.spec_base import StrictModel, as_matrix, check_psd
from synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from synthesis.delayed_output_lq import DelayedOutputProblem, default_max_spectral_radius

PLANTS = ("kim_flexible_joint", "linear")


class MethodSpec(StrictModel):
    """Delayed-output feedback with discrete error integrators, gains minimising eq (8)."""

    kind: Literal["delayed_output_lq"]
    h: int = Field(2, ge=1, description="basic delay between fed-back output samples, samples")
    n_delays: int = Field(3, ge=0, le=20, description="delayed samples fed back besides y(k)")
    integrators: int = Field(2, ge=1, le=3, description="discrete error integrators (1 step, 2 ramp)")
    Q: list[float] | list[list[float]] = Field(
        description="weight on (x, integrators): a diagonal list or a full PSD matrix"
    )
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
    seed: int = Field(0, description="seed of the multi-start generator")
    max_iter: int = Field(300, ge=1, description="IPOPT iteration limit per start")


def check_spec(spec) -> None:
    """Cross-field checks: sample time present, Q sized to the plant, PSD."""
    if spec.sample_time is None:
        raise ValueError("sample_time is required for method delayed_output_lq")
    n = spec.plant.build().n_states
    m = spec.method.integrators
    try:
        Q = as_matrix(spec.method.Q, "method.Q", (n + m, n + m))
        check_psd(Q, "method.Q")
    except ValueError as exc:
        raise ValueError(str(exc)) from None


def _structure(spec) -> DelayedOutputStructure:
    m = spec.method
    return DelayedOutputStructure(spec.sample_time, m.h, m.n_delays, m.integrators)


def problem(spec) -> tuple[DelayedOutputProblem, str]:
    """The design problem of a spec and why its spectral-radius bound has the value it has."""
    m = spec.method
    plant = spec.plant.build()
    structure = _structure(spec)
    n = plant.n_states
    Q = as_matrix(m.Q, "method.Q", (n + m.integrators, n + m.integrators))
    if m.max_spectral_radius is not None:
        rmax, why = m.max_spectral_radius, "method.max_spectral_radius from the spec"
    else:
        rmax, why = default_max_spectral_radius(spec.sample_time, spec.requirements.settling_time)
    return DelayedOutputProblem(plant, structure, Q, m.R, m.initial_condition, rmax), why


def linear_requirements(spec, prob: DelayedOutputProblem, gains) -> tuple[dict, dict]:
    """Step requirements evaluated on the linear sampled closed loop (at the sample instants)."""
    from verification.checks import step_metrics

    T = spec.sample_time
    horizon = max(30.0, 6.0 * (spec.requirements.settling_time or 5.0))
    n = int(math.ceil(horizon / T))
    y = prob.loop.step_response(gains, n)
    t = np.arange(n) * T
    sm = step_metrics(t, y, 1.0)
    metrics = {"overshoot": float(sm.overshoot), "settling_time": float(sm.settling_time)}
    req = {}
    r = spec.requirements
    for name in ("settling_time", "overshoot"):
        limit = getattr(r, name)
        if limit is not None:
            v = metrics[name]
            req[name] = {"value": v, "limit": float(limit), "pass": bool(np.isfinite(v) and v <= limit)}
    return req, metrics


def evaluate_gains(spec, gains: dict[str, float]) -> dict:
    """Cost, spectral radius and linear step metrics of given gains under this spec's problem."""
    prob, _ = problem(spec)
    c = DelayedOutputController.from_dict(prob.structure, gains)
    req, metrics = linear_requirements(spec, prob, c.gains)
    return {
        "gains": c.gains_dict(),
        "cost": prob.cost(c.gains),
        "spectral_radius": prob.loop.spectral_radius(c.gains),
        "linear_step": metrics,
        "requirements": req,
    }


def synth(spec) -> dict:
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
    out = {
        "method": "delayed_output_lq",
        "gains": res.gains,
        "cost": res.cost,
        "spectral_radius": res.spectral_radius,
        "status": res.status,
        "success": res.success,
        "requirements": req,
        "structure": {
            "T": prob.structure.T,
            "h": prob.structure.h,
            "n_delays": prob.structure.n_delays,
            "integrators": prob.structure.n_integrators,
            "delays_samples": list(prob.structure.delays),
        },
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
    if spec.paper and "gains" in spec.paper:
        out["paper"] = evaluate_gains(spec, spec.paper["gains"])
    if not res.success:
        out["failure"] = (
            f"IPOPT did not converge ({res.status}) on any of {res.n_starts} starts; "
            f"best point kept for inspection, not a design"
        )
    return out


def failed(result: dict) -> str | None:
    return result.get("failure")


def summary(result: dict) -> str:
    lines = [f"method: delayed_output_lq   initial condition: {result['initial_condition']}"]
    paper = result.get("paper", {}).get("gains", {})
    hdr = f"  {'gain':<6}{'servosynth':>14}" + (f"{'paper':>12}" if paper else "")
    lines.append(hdr)
    for k, v in result["gains"].items():
        lines.append(f"  {k:<6}{v:>14.5g}" + (f"{paper[k]:>12.5g}" if paper else ""))
    p = result.get("paper", {})

    def row(label, ours, theirs, fmt="{:.6g}"):
        s = f"  {label:<22}{fmt.format(ours):>14}"
        if theirs is not None:
            s += f"{fmt.format(theirs):>12}"
        return s

    lines.append(row("cost J", result["cost"], p.get("cost")))
    lines.append(
        row("spectral radius", result["spectral_radius"], p.get("spectral_radius"))
        + f"   (bound {result['max_spectral_radius']:.4g}"
        + (", active)" if result["constraint_active"] else ")")
    )
    for name, r in result["requirements"].items():
        ours = r["value"]
        theirs = p.get("requirements", {}).get(name, {}).get("value")
        lines.append(row(name, ours, theirs) + f"   limit {r['limit']:g}: {'pass' if r['pass'] else 'FAIL'}")
    s = result["solver"]
    lines.append(
        f"  solver: {s['status']} after {s['iterations']} iterations, |grad L| = "
        f"{s['lagrangian_gradient_norm']:.2e}, {s['n_converged']}/{s['n_starts']} starts converged, "
        f"{s['wall_time_s']:.2f} s"
    )
    return "\n".join(lines)
