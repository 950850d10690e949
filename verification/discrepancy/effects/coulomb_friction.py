"""Coulomb friction different from the spec's on one friction element (each COULOMB parameter): N·m.

Bound: at most the torque the run's largest command holds at rest on that element's velocity
(more friction than the drive can overcome would never have let the joint move as it did).
"""

from __future__ import annotations

from servosynth.plants.parameters import Role
from servosynth.verification.discrepancy.effects import Candidate, Context, holding_torque

NAME = "coulomb_friction"


def candidates(ctx: Context) -> list[Candidate]:
    if ctx.model.loop.get("friction", True) is False:
        return []
    plant = ctx.model.build()
    cols = {e.velocity_index: e.column for e in plant.friction}
    out = []
    for p in ctx.model.plant.parameters():
        if p.role != Role.COULOMB or p.velocity_index is None:
            continue
        col = cols.get(p.velocity_index)
        if col is None:  # level 0 in the spec: the element's column from the plant at level 1
            col = next(
                e.column
                for e in ctx.model.changed(_with(ctx.model.plant, p.name, 1.0)).build().friction
                if e.velocity_index == p.velocity_index
            )
        hi = holding_torque(plant, p.velocity_index, col, ctx.u_peak)
        out.append(
            Candidate(
                NAME,
                p.name,
                p.unit or "N·m",
                (0.0, max(hi, 2 * p.value)),
                p.value,
                f"{p.where} side",
                plant_key=p.name,
                scale="log0",
                preference=2,
            )
        )
    return out


def _with(spec, name, value):
    return spec.with_parameters(**{name: value})
