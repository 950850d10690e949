"""DAC step of the command: input units. Only a closed-loop replay can see it (a logged command is
already quantised). Bounds: peak / 4096 (12 bits over the run's range) to peak / 4, log scale; the
residual is piecewise constant in the step, so the search uses a dense multi-start grid."""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context

NAME = "quantization"


def candidates(ctx: Context) -> list[Candidate]:
    lo = ctx.u_peak / 4096.0
    if ctx.replay != "closed" or lo <= 0:
        return []
    nominal = float(ctx.model.loop.get("dac_step") or lo)
    return [
        Candidate(
            NAME,
            "dac_step",
            "input units",
            (lo, max(ctx.u_peak / 4.0, 2 * nominal)),
            nominal,
            "DAC",
            loop_key="dac_step",
            none_at=lo,
            scale="log",
            convex=False,
            preference=5,
        )
    ]
