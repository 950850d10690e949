"""Amplifier dead band (after the log point): half-width, input units. ``|u| <= dead_zone`` gives no
drive, beyond it ``u - dead_zone sign(u)``; with a command offset it is an asymmetric dead band.
Bound: 95 % of the run's peak command (a wider band would have stopped the drive)."""

from __future__ import annotations

from servosynth.verification.discrepancy.effects import Candidate, Context, loop_value

NAME = "dead_zone"
# experiments that separate this effect from a look-alike the record cannot tell from it
HINTS = {
    "coulomb_friction": (
        "a slow command reversal or an open-loop staircase of small command steps through zero (a dead "
        "band acts on the command, friction on the velocity: they differ while braking)"
    ),
}


def candidates(ctx: Context) -> list[Candidate]:
    nominal = loop_value(ctx.model, "dead_zone")
    return [
        Candidate(
            NAME,
            "dead_zone",
            "input units",
            (0.0, max(0.95 * ctx.u_peak, 2 * nominal)),
            nominal,
            "amplifier",
            loop_key="dead_zone",
            scale="log0",
            convex=False,
            preference=1,
        )
    ]
