"""Gear backlash: a dead band of total width ``b`` (rad of the spring's deflection) in a shaft spring
between two inertias, the contact model of :class:`~servosynth.plants.linear.GearBacklash`. One
candidate per BACKLASH parameter of the plant spec (its ``where`` names the spring's element).

Bound: twice the deflection the run's peak command puts on that spring at stall (the load held):
a play much wider than any deflection the drive can make would leave the joint loose everywhere.
"""

from __future__ import annotations

import numpy as np

from servosynth.plants.parameters import Role
from servosynth.verification.discrepancy.effects import Candidate, Context, holding_torque

NAME = "gear_backlash"
# experiments that separate this effect from a look-alike the record cannot tell from it
HINTS = {
    "backlash": (
        "a run with the shaft held loaded on one side (a load torque or a slope): play in the command path "
        "still acts at every command reversal, gear play only where the shaft torque reverses"
    ),
    "stiffness_scale": (
        "steps of two sizes: the gear play's lost motion is a fixed angle, a softer shaft's deflection grows "
        "with the torque"
    ),
    "coulomb_friction": (
        "a slow torque reversal at standstill, measured at the load: gear play lets the motor move alone "
        "through the gap, friction holds both"
    ),
}


def candidates(ctx: Context) -> list[Candidate]:
    params = [p for p in ctx.model.plant.parameters() if p.role == Role.BACKLASH]
    if not params:
        return []
    plant = ctx.model.build()
    springs = {g.name: g for g in plant.gear_backlash}
    out = []
    for p in params:
        g = springs.get(p.where) or (plant.gear_backlash[0] if len(plant.gear_backlash) == 1 else None)
        if g is None or not g.stiffness > 0:
            continue
        col = plant.E_disturbance if plant.E_disturbance is not None else np.asarray(g.column, float)
        tau = holding_torque(plant, int(np.argmax(np.abs(col))), col, ctx.u_peak)
        hi = max(2.0 * tau / g.stiffness, 2.0 * p.value)
        if not (np.isfinite(hi) and hi > 0):
            continue
        out.append(
            Candidate(
                NAME,
                p.name,
                p.unit or "rad",
                (0.0, hi),
                p.value,
                f"{p.where or g.name} spring",
                plant_key=p.name,
                scale="log0",
                convex=False,
                preference=4,
            )
        )
    return out
