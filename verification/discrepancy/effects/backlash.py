"""Play between the logged command and the amplifier (a mechanical or hysteretic command path): play
width, input units. The output follows only after the input has moved through the play. Bound: half
the run's peak command. (Gear backlash between motor and load is a contact in the plant, not this.)"""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value

NAME = "backlash"
# experiments that separate this effect from a look-alike the record cannot tell from it
HINTS = {
    "dead_zone": ("a command that reverses without crossing zero (play acts at every reversal)"),
}


def candidates(ctx: Context) -> list[Candidate]:
    nominal = loop_value(ctx.model, "backlash")
    return [
        Candidate(
            NAME,
            "backlash",
            "input units",
            (0.0, max(0.5 * ctx.u_peak, 2 * nominal)),
            nominal,
            "command path",
            loop_key="backlash",
            scale="log0",
            convex=False,
            preference=5,
        )
    ]
