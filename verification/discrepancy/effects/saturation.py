"""Amplifier saturation after the log point: |u| <= saturation, input units.

Bounds: 5 % to 100 % of the run's peak command (a limit above the peak changes nothing, so the upper
bound is the no-effect value).
"""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context

NAME = "saturation"
# experiments that separate this effect from a look-alike the record cannot tell from it
HINTS = {
    "input_gain_scale": ("steps of two sizes (saturation depends on the amplitude)"),
}


def candidates(ctx: Context) -> list[Candidate]:
    nominal = ctx.model.loop.get("saturation")
    hi = ctx.u_peak if nominal is None else min(float(nominal), ctx.u_peak)
    if hi <= 0:
        return []
    return [
        Candidate(
            NAME,
            "saturation",
            "input units",
            (0.05 * hi, hi),
            hi,
            "amplifier",
            loop_key="saturation",
            none_at=hi if nominal is None else None,
            scale="log",
            preference=2,
        )
    ]
