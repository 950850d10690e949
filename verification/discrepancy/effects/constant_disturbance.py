"""Constant load torque (gravity, a spring balancer's offset) through the plant's disturbance column: N·m
(or the unit a linear plant spec gives its forces).

Bound: ± the torque the run's largest command holds at rest against that column.
"""

from __future__ import annotations

import numpy as np

from servosynth.verification.discrepancy.effects import Candidate, Context, holding_torque, loop_value

NAME = "constant_disturbance"


def candidates(ctx: Context) -> list[Candidate]:
    plant = ctx.model.build()
    E = plant.E_disturbance
    if E is None or not np.any(E):
        return []
    hi = holding_torque(plant, int(np.argmax(np.abs(E))), E, ctx.u_peak)
    if not np.isfinite(hi) or hi <= 0:
        return []
    nominal = loop_value(ctx.model, "disturbance")
    return [
        Candidate(
            NAME,
            "disturbance",
            getattr(ctx.model.plant, "force_unit", lambda: "N·m")(),  # a linear spec names its own
            (min(-hi, nominal), max(hi, nominal)),
            nominal,
            "load side",
            loop_key="disturbance",
            scale="symlog",
            preference=0,
        )
    ]
