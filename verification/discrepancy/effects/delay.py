"""Time from the sample instant to the applied command (computation, communication): s, in [0, 0.95 T].

A plant-replay candidate only when the command log is not finer than the sample time; otherwise the
log's change instants measure the delay directly (:mod:`..command`).
"""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value

NAME = "delay"
# experiments that separate this effect from a look-alike the record cannot tell from it
HINTS = {
    "sensor_lag": (
        "a fast reference step or a chirp up to the sample rate (a delay shifts the phase linearly in "
        "frequency, a filter also attenuates)"
    ),
}


def candidates(ctx: Context) -> list[Candidate]:
    if ctx.delay_measured:
        return []
    nominal = loop_value(ctx.model, "computational_delay")
    return [
        Candidate(
            NAME,
            "computational_delay",
            "s",
            (0.0, 0.95 * ctx.T),
            nominal,
            "controller output",
            loop_key="computational_delay",
            preference=2,
        )
    ]
