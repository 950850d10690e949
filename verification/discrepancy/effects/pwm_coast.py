"""Coast-mode PWM (discontinuous armature current) after the log point: the fraction of each PWM
off-time in which an H-bridge in coast (fast-decay) mode carries no current, in [0, 1].

A bridge that floats its outputs between pulses lets the current die out; the terminals then sit at
the back-EMF, so the back-EMF only acts while the bridge conducts. Past a friction dead band the
speed rises far faster than ``duty x supply`` predicts and then flattens towards the no-load speed
(:attr:`~servosynth.verification.sampled.LoopOptions.pwm_coast`).

Offered when the spec says the amplifier is a PWM bridge (``verification.pwm_supply``, its supply)
and the input drives a motor speed with its back-EMF (:func:`~servosynth.verification.sampled.
pwm_coast_state`): a linear amplifier has no off-time, and the replay of this effect costs one set of
exponentials per duty level.
"""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value
from servosynth.verification.sampled import pwm_coast_state

NAME = "pwm_coast"


def candidates(ctx: Context) -> list[Candidate]:
    supply = ctx.model.loop.get("pwm_supply")
    if supply is None:
        return []
    try:
        pwm_coast_state(ctx.model.build())
    except ValueError:
        return []  # the spec check warns about it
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
        )
    ]
