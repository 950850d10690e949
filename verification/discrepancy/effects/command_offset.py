"""Constant offset added to the command at the amplifier input (amplifier or DAC zero error): input
units, within ± a quarter of the run's peak command. With a dead band the pair is an asymmetric dead
band with thresholds ``dead_zone + offset`` (positive) and ``dead_zone - offset`` (negative)."""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value

NAME = "command_offset"
# experiments that separate this effect from a look-alike the record cannot tell from it
HINTS = {
    "constant_disturbance": (
        "steps of both signs and a run into the amplifier limit (an offset passes the amplifier's dead "
        "band and saturation, a load torque does not)"
    ),
}


def candidates(ctx: Context) -> list[Candidate]:
    nominal = loop_value(ctx.model, "command_offset")
    hi = max(0.25 * ctx.u_peak, abs(nominal))
    return [
        Candidate(
            NAME,
            "command_offset",
            "input units",
            (-hi, hi),
            nominal,
            "amplifier input",
            loop_key="command_offset",
            preference=8,
            scale="symlog",
        )
    ]
