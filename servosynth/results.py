"""Outcomes and requirement checks shared by every result, and the typed result of ``verify``.

``synth`` returns a :class:`~servosynth.design.Design`; ``verify`` a :class:`VerificationResult`,
whose JSON is its ``--out`` contract. The common fields have one name and one meaning across methods;
what only one method's ``verify`` computes goes into ``extra`` and appears as further top-level keys of
the JSON (their names are part of the contract too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any


class Outcome(str, Enum):
    """What a result amounts to; the command line's exit code follows from it."""

    OK = "ok"
    """A design (or a verified loop) that meets every stated requirement."""
    REQUIREMENT_FAILED = "requirement_failed"
    """The solver or the simulation ran to the end, and a stated requirement fails."""
    SOLVER_FAILED = "solver_failed"
    """The optimiser stopped before a certified optimum: the point is kept for inspection, not a design."""
    INFEASIBLE = "infeasible"
    """The method's own conditions fail (e.g. an empty Γ*, no stabilising gains found)."""

    @property
    def exit_code(self) -> int:
        return 0 if self is Outcome.OK else 1


@dataclass(frozen=True)
class Requirement:
    """One requirement check: ``value`` against ``limit`` (passed when ``value <= limit``, unless stated)."""

    value: float | None
    limit: float | None
    passed: bool
    note: str = ""

    @classmethod
    def upper(cls, value: float, limit: float, note: str = "") -> Requirement:
        """``value <= limit``; a NaN or infinite value fails."""
        value = float(value)
        return cls(value, float(limit), bool(math.isfinite(value) and value <= limit), note)

    def to_json(self) -> dict:
        out = {"value": self.value, "limit": self.limit, "pass": self.passed}
        if self.note:
            out["note"] = self.note
        return out


def _requirements_json(reqs: dict[str, Requirement]) -> dict:
    return {k: r.to_json() for k, r in reqs.items()}


def failed_requirements(reqs: dict[str, Requirement]) -> list[str]:
    return [k for k, r in reqs.items() if not r.passed]


@dataclass(frozen=True)
class VerificationResult:
    """What ``verify`` found on the nonlinear sampled-data loop.

    ``passed`` is True when every requirement holds; ``requirements`` always includes ``stable``.
    """

    method: str
    gains: dict[str, float]
    requirements: dict[str, Requirement]
    timings_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements.values())

    @property
    def outcome(self) -> Outcome:
        return Outcome.OK if self.passed else Outcome.REQUIREMENT_FAILED

    def to_json(self) -> dict:
        return {
            "method": self.method,
            "gains": dict(self.gains),
            "passed": self.passed,
            "outcome": self.outcome.value,
            "requirements": _requirements_json(self.requirements),
            "timings_s": dict(self.timings_s),
            **self.extra,
        }

    def __getitem__(self, key: str):
        return self.to_json()[key]
