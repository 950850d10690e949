"""What a plant-set optimum leans on: its binding constraints, its KKT residuals and a verdict in words."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from servosynth.synthesis.nlp import GainNLP
from servosynth.synthesis.plant_set_design.blocks import LimitCycleBlock, StepRowsBlock
from servosynth.synthesis.plant_set_design.results import Binding

if TYPE_CHECKING:
    from servosynth.synthesis.ipopt import IpoptRun
from servosynth.synthesis.spectral_radius import DiscBlock

ACTIVE_TOL = 1e-4
"""Relative distance from its limit within which a constraint is at its bound (active): far above
BACK_OFF and IPOPT's tolerances, far below a margin anyone would read as slack. An interior-point
multiplier of an inactive row is small but not zero, so a multiplier alone does not make a row active."""


def binding(nlp: GainNLP, run: IpoptRun) -> tuple[Binding, ...]:
    """Constraints at their bound (within :data:`ACTIVE_TOL`) with a multiplier above 1e-6 of the
    largest one, largest first."""
    out = []
    lam, g = run.lam_g, run.g
    K = run.x[: nlp.p]

    def at_bound(i: int, scale: float) -> bool:
        gap = min(abs(g[i] - nlp.lbg[i]), abs(nlp.ubg[i] - g[i]))
        return bool(gap <= ACTIVE_TOL * scale)

    if nlp.epigraph:
        t = abs(float(run.x[nlp.p]))
        for i, c in enumerate(nlp.costs):
            if lam[i] > 1e-6 and at_bound(i, max(t, 1e-300)):
                out.append(
                    Binding(
                        "worst_case_cost" if c.requirement == "cost" else c.requirement,
                        c.plant_label,
                        float(lam[i]),
                        "epigraph",
                    )
                )
    for b, (rows, ent, _, _) in zip(nlp.constraints, nlp._layout, strict=True):
        lb = lam[rows]
        if lb.size == 0:
            continue
        j = int(np.argmax(np.abs(lb)))
        if isinstance(b, DiscBlock):  # Jury rows have no unit of their own: judge the radius itself
            active = b.loop.spectral_radius(K) >= b.rmax * (1 - ACTIVE_TOL)
        else:
            active = at_bound(rows.start + j, abs(getattr(b, "slack_scale", 1.0)))
        if not active:
            continue
        where = ""
        if isinstance(b, StepRowsBlock):
            where = f"sample {b.rows[ent[j]] + 1}"
        elif isinstance(b, DiscBlock):
            where = "Jury row" if ent[j] < 3 else f"mode {ent[j] - 2}"
        elif isinstance(b, LimitCycleBlock):
            where = f"{b.cut} friction"
        out.append(Binding(b.requirement, b.plant_label, float(abs(lb[j])), where))
    top = max((b.multiplier for b in out), default=0.0)
    return tuple(
        sorted(
            (b for b in out if b.multiplier > 1e-6 * max(top, 1e-300) and b.multiplier > 1e-8),
            key=lambda b: -b.multiplier,
        )
    )


def kkt_norms(nlp: GainNLP, run: IpoptRun) -> tuple[float, float]:
    """Norms of the objective gradient and of the Lagrangian gradient (IPOPT's multipliers)."""
    gf = nlp.grad_f(run.x)
    gL = gf + run.lam_g @ nlp.jac_g(run.x) + run.lam_x
    return float(np.linalg.norm(gf)), float(np.linalg.norm(gL))


def verdict(reps, feasible, success, compromise, status, binding) -> str:
    if success:
        return (
            "every requirement holds at every plant of the set "
            "(the linear sampled loop; verify checks the nonlinear one)"
        )
    failed = [
        f"{k} at {p.label} ({r.value:.4g} {'>' if r.kind == 'max' else '<'} {r.limit:.4g})"
        for p in reps
        for k, r in p.requirements.items()
        if not r.passed
    ]
    names = sorted({b.requirement for b in binding if b.requirement not in ("worst_case_cost",)})
    if compromise:
        return (
            f"found no gains meeting every requirement ({status}); best compromise found violates "
            + "; ".join(failed)
            + (f"; binding: {', '.join(names)}" if names else "")
            + ". This is a local search result, not a proof: relax a limit or change the structure."
        )
    if feasible:
        return f"requirements hold but IPOPT stopped with {status}: not a certified optimum"
    return f"IPOPT stopped with {status}; violated: " + "; ".join(failed)
