"""Viscous friction different from the spec's on one velocity (each VISCOUS parameter): N·m·s/rad.

Bound: the viscous torque at the nominal replay's peak speed stays below the torque the run's largest
command holds at rest there.
"""

from __future__ import annotations

import numpy as np

from servosynth.plants.parameters import Role
from servosynth.verification.discrepancy.effects import Candidate, Context, holding_torque

NAME = "viscous_friction"


def candidates(ctx: Context) -> list[Candidate]:
    plant = ctx.model.build()
    out = []
    for p in ctx.model.plant.parameters():
        if p.role != Role.VISCOUS or p.velocity_index is None:
            continue
        v = p.velocity_index
        col = np.zeros(plant.n_states)
        col[v] = 1.0
        hold = holding_torque(plant, v, _column(plant, v), ctx.u_peak)
        speed = float(ctx.v_peak[v]) if ctx.v_peak.size > v and ctx.v_peak[v] > 0 else 1.0
        hi = hold / speed
        if not np.isfinite(hi) or hi <= 0:
            continue
        out.append(
            Candidate(
                NAME,
                p.name,
                p.unit or "N·m·s/rad",
                (0.0, max(hi, 2 * p.value)),
                p.value,
                f"{p.where} side",
                plant_key=p.name,
                scale="log0",
                preference=4,
            )
        )
    return out


def _column(plant, v):
    for e in plant.friction:
        if e.velocity_index == v:
            return e.column
    if plant.E_disturbance is not None and plant.E_disturbance[v] != 0:
        return plant.E_disturbance
    col = np.zeros(plant.n_states)
    col[v] = 1.0
    return col
