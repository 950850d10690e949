"""The typed result of ``synth``: one frozen :class:`Design` per method, whose JSON is the gains file.

As cvxpy's and diffrax's ``Solution``, ``synth`` returns one object holding the controller structure
(its sample time ``T`` included), the gains, the solver report, the requirement results and what only
the method computes (a subclass per method: Kim's plant set and Pareto front, Kang's Γ-sets and μ*,
Nikolić's per-joint tables). ``verify``, ``report``, ``sweep``, ``tune-limit-cycle`` and ``diagnose``
take it. :meth:`Design.to_json` writes the ``synth --out`` contract and :meth:`Design.from_json` reads
it back into the same type. A hand-written ``{"gains": {...}}`` file is a :class:`Gains`: the spec's
structure and the gains alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, model_serializer

from servosynth.results import Outcome, Requirement

__all__ = ["Design", "Gains", "Record", "RequirementField", "Structure", "requirement_from_json"]


class Record(BaseModel):
    """A frozen part of a design's JSON: its fields are the JSON keys, in order.

    Keys in ``omit_if_none`` are left out of the JSON while ``None`` (today's files do not have them);
    keys a reader does not know are ignored, so a file from a later version still reads.
    """

    model_config = ConfigDict(frozen=True, extra="ignore")
    omit_if_none: ClassVar[frozenset[str]] = frozenset()

    @model_serializer(mode="wrap")
    def _without_absent(self, handler):
        out = handler(self)
        return {k: v for k, v in out.items() if not (v is None and k in self.omit_if_none)}


def requirement_from_json(data: Any) -> Requirement:
    """A :class:`~servosynth.results.Requirement` from its JSON ``{value, limit, pass, note}``."""
    if isinstance(data, Requirement):
        return data
    if not isinstance(data, Mapping) or "pass" not in data:
        raise ValueError("expected a mapping with value, limit and pass")
    note = data.get("note", "")
    return Requirement(data.get("value"), data.get("limit"), bool(data["pass"]), str(note or ""))


RequirementField = Annotated[
    Requirement, PlainValidator(requirement_from_json), PlainSerializer(lambda r: r.to_json())
]
"""A requirement check as a design's JSON holds it."""


class Structure(Record):
    """Base of a method's controller structure: what the gains belong to, as the spec states it.

    ``sources`` names, per field, the spec field it comes from and its unit; a gains file whose
    structure differs from the spec's in one of them is refused (:meth:`mismatch`).
    """

    sources: ClassVar[dict[str, tuple[str, str]]] = {}

    @property
    def gain_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    def mismatch(self, spec_structure: Structure) -> str | None:
        """``"structure.T: 0.01 s, but the spec's sample_time is 0.05 s"`` for the first field that
        differs from the spec's structure; None when every field fits."""
        for name, (source, unit) in self.sources.items():
            mine, theirs = getattr(self, name), getattr(spec_structure, name)
            if not _same(mine, theirs):
                stated, wanted = _shown(mine, unit), _shown(theirs, unit)
                return f"structure.{name}: {stated}, but the spec's {source} is {wanted}"
        return None


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)
    return a == b


def _shown(value, unit: str) -> str:
    if value is None:
        return "none"
    if isinstance(value, float):
        value = f"{value:g}"
    elif isinstance(value, list | tuple):
        value = ", ".join(map(str, value)) or "none"
    return f"{value} {unit}".rstrip()


@dataclass(frozen=True)
class Gains:
    """Gains of a controller structure without design data: a hand-written ``{"gains": {...}}`` file.

    Attributes
    ----------
    method : str
        The method's ``kind``.
    structure : Structure
        The spec's structure (the file states none).
    gains : dict of str to float
        Named as ``structure.gain_names``.
    """

    method: str
    structure: Structure
    gains: dict[str, float]


class Design(Record):
    """What ``synth`` computed, as one frozen object (a subclass per method adds its own fields).

    Attributes
    ----------
    method : str
        The method's ``kind`` (the discriminator of :meth:`from_json`).
    structure : Structure
        The controller structure the gains belong to (Kim: ``T``, ``h``, ``n_delays``, integrators).
    gains : dict of str to float
        The gains, named as the method's control law names them (see ``control_law``).
    cost : float or None
        The optimised cost, where the method has one.
    spectral_radius : float or None
        Stability figure of the designed loop; ``spectral_radius_meaning`` says which one.
    spectral_radius_meaning : str
    status : str
        The solver's or the method's own status text (e.g. IPOPT's ``Solve_Succeeded``).
    outcome : Outcome
    success : bool
        The solver (or the method's own procedure) ran to a certified end; independent of requirements.
    requirements : dict of str to Requirement
        Requirement checks the method can evaluate at design time, named as the spec names them.
    control_law : str
        The law the gains belong to, in words and symbols a user can implement.
    timings_s : dict of str to float
        Wall times, s (``total`` is the whole call).
    failure : str, optional
        Why this is not a design (outcome not OK), in one sentence.
    """

    omit_if_none: ClassVar[frozenset[str]] = frozenset({"failure"})

    method: str
    gains: dict[str, float]
    cost: float | None = None
    spectral_radius: float | None = None
    spectral_radius_meaning: str = ""
    status: str
    outcome: Outcome
    success: bool
    requirements: dict[str, RequirementField] = Field(default_factory=dict)
    control_law: str = ""
    timings_s: dict[str, float] = Field(default_factory=dict)
    failure: str | None = None

    def to_json(self) -> dict:
        """The ``synth --out`` JSON: the common keys, the method's own, then ``failure`` if any."""
        out = self.model_dump(mode="json")
        failure = out.pop("failure", None)
        if failure is not None:
            out["failure"] = failure
        return out

    @classmethod
    def from_json(cls, data: Mapping) -> Design:
        """The design a ``synth --out`` JSON holds, as the type of its ``method`` (ValueError if unknown)."""
        from servosynth import methods

        if cls is Design:
            cls = methods.get(str(data.get("method"))).Design
        return cls.model_validate(dict(data))

    def with_gains(self, gains: Mapping[str, float]) -> Design:
        """This design with other gains of the same structure (the design data no longer describes them)."""
        return self.model_copy(update={"gains": {k: float(gains[k]) for k in self.gains}})
