"""Coast-mode PWM (discontinuous armature current) after the log point: the fraction of each PWM
off-time in which an H-bridge in coast (fast-decay) mode carries no current, in [0, 1].

A bridge that floats its outputs between pulses lets the current die out; the terminals then sit at
the back-EMF, so the back-EMF only acts while the bridge conducts. Past a friction dead band the
speed rises far faster than ``duty x supply`` predicts and then flattens towards the no-load speed
(:attr:`~servosynth.verification.simulate.LoopOptions.pwm_coast`).

Offered when the spec says the amplifier is a PWM bridge (``verification.pwm_supply``, its supply)
and the input drives one state with damping on it (the back-EMF's state): a linear amplifier has no
off-time, and the replay of this effect costs one set of exponentials per duty level.
"""

from __future__ import annotations

import numpy as np
from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value

NAME = "pwm_coast"


def candidates(ctx: Context) -> list[Candidate]:
    supply = ctx.model.loop.get("pwm_supply")
    plant = ctx.model.build()
    rows = np.flatnonzero(plant.B[:, 0])
    if supply is None or rows.size != 1 or not plant.A[rows[0], rows[0]] < 0:
        return []
    return [
        Candidate(
            NAME,
            "pwm_coast",
            "-",
            (0.0, 1.0),
            loop_value(ctx.model, "pwm_coast"),
            f"H-bridge, supply {float(supply):.4g} input units",
            loop_key="pwm_coast",
            preference=7,
        )  # fmt: skip
    ]
