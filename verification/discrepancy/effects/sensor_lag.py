"""First-order filter between the output and the sampler (sensor, anti-alias filter): time constant, s.

Bounds: T/200 to 5 T, log scale; the lower bound stands for "no lag".
"""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value

NAME = "sensor_lag"


def candidates(ctx: Context) -> list[Candidate]:
    lo = ctx.T / 200.0
    nominal = loop_value(ctx.model, "sensor_lag", lo)
    return [
        Candidate(
            NAME,
            "sensor_lag",
            "s",
            (lo, max(5.0 * ctx.T, 2 * nominal)),
            nominal,
            "sensor",
            loop_key="sensor_lag",
            none_at=lo,
            scale="log",
            preference=3,
        )
    ]
