"""The ``delayed_output_lq`` design: Kim's controller structure and everything ``synth`` reports about it."""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field, computed_field

from servosynth.design import Design, Record, RequirementField, Structure
from servosynth.synthesis.delayed_output import DelayedOutputStructure


class KimStructure(Structure):
    """Kim's controller structure (eqs (6)-(7)): what a set of gains ``K1 ... K(d+1+m)`` belongs to.

    Attributes
    ----------
    T : float
        Sample time, s.
    h : int
        Basic delay between fed-back output samples, samples.
    n_delays : int
        Delayed output samples fed back besides ``y(k)``.
    integrators : int
        Discrete error integrators.
    delays_samples : list of int
        The delays of the fed-back samples, ``0, h, ..., n_delays h`` (derived).
    """

    sources: ClassVar[dict[str, tuple[str, str]]] = {
        "T": ("sample_time", "s"),
        "h": ("method.h", ""),
        "n_delays": ("method.n_delays", ""),
        "integrators": ("method.integrators", ""),
    }

    T: float = Field(gt=0)
    h: int = Field(ge=1)
    n_delays: int = Field(ge=0)
    integrators: int = Field(ge=1)

    @computed_field
    @property
    def delays_samples(self) -> list[int]:
        return list(self.sampled.delays)

    @property
    def sampled(self) -> DelayedOutputStructure:
        """The structure as the synthesis layer takes it."""
        return DelayedOutputStructure(self.T, self.h, self.n_delays, self.integrators)

    @property
    def gain_names(self) -> tuple[str, ...]:
        return self.sampled.gain_names


class SolverReport(Record):
    """How IPOPT ended the design solve (the best of ``n_starts`` starts)."""

    name: str = "ipopt"
    status: str
    iterations: int
    gradient_norm: float | None
    lagrangian_gradient_norm: float | None
    n_starts: int
    n_converged: int
    wall_time_s: float


class LinearStep(Record):
    """Unit-step figures of the linear sampled closed loop: overshoot (fraction), 2 % settling time (s)."""

    overshoot: float | None
    settling_time: float | None


class PaperEvaluation(Record):
    """The paper's eq (11) gains under the spec's own cost and requirements."""

    gains: dict[str, float]
    cost: float | None
    spectral_radius: float | None
    linear_step: LinearStep
    requirements: dict[str, RequirementField]


class PredictedLimitCycle(Record):
    """The largest stable limit cycle the describing function predicts: ω (rad/s), M1 (output units)."""

    omega: float
    M1: float
    element: str


class PlantMember(Record):
    """One plant of the set at the design's gains (linear sampled loop, describing function).

    ``requirements`` are named by the quantity the synthesis layer checks (``sensitivity_peak``,
    ``gain_margin_db``, ...), ``margins`` are those of the loop broken at the plant input.
    """

    label: str
    parameters: dict[str, Any]
    cost: float | None
    spectral_radius: float | None
    requirements: dict[str, RequirementField]
    predicted_limit_cycle: PredictedLimitCycle | None
    margins: dict[str, float | None]


class BindingRow(Record):
    """A constraint the optimum leans on: its multiplier and where it binds."""

    requirement: str
    plant: str
    multiplier: float | None
    where: str


class ParetoRow(Record):
    """One design of the front of cost against the worst predicted ``M1`` (``M1_bound`` None: the cost
    optimum)."""

    M1_bound: float | None
    objective_value: float | None
    worst_M1: float | None
    success: bool
    status: str
    gains: dict[str, float]


class KimDesign(Design):
    """Kim's design: the common fields, the structure, the spectral-radius bound, IPOPT's report and,
    for a requirement-constrained design over a plant set, every plant, the binding constraints and the
    Pareto front.

    Attributes
    ----------
    structure : KimStructure
    initial_condition : {"literal", "relaxed"}
        The initial state of the cost (8).
    max_spectral_radius : float
        The bound on the closed-loop spectral radius; ``max_spectral_radius_reason`` says where it came
        from, ``constraint_active`` whether the design sits on it.
    solver : SolverReport
    linear_step : LinearStep
        Of the nominal plant.
    objective, worst_plant, feasible, compromise, verdict, binding, plant_set, nominal_plant
        The requirement-constrained design over the plant set (absent for the plain LQ design).
    pareto, pareto_note
        The front of cost against the predicted ``M1``, when asked for.
    paper : PaperEvaluation
        The paper's eq (11) gains under the same cost, when the spec gives them.
    """

    omit_if_none: ClassVar[frozenset[str]] = Design.omit_if_none | {
        "objective",
        "worst_plant",
        "feasible",
        "compromise",
        "verdict",
        "binding",
        "plant_set",
        "nominal_plant",
        "pareto",
        "pareto_note",
        "paper",
    }

    method: Literal["delayed_output_lq"] = "delayed_output_lq"
    structure: KimStructure
    initial_condition: Literal["literal", "relaxed"]
    max_spectral_radius: float
    max_spectral_radius_reason: str
    constraint_active: bool
    solver: SolverReport
    linear_step: LinearStep
    objective: Literal["worst", "mean"] | None = None
    worst_plant: str | None = None
    feasible: bool | None = None
    compromise: bool | None = None
    verdict: str | None = None
    binding: list[BindingRow] | None = None
    plant_set: list[PlantMember] | None = None
    nominal_plant: str | None = None
    pareto: list[ParetoRow] | None = None
    pareto_note: str | None = None
    paper: PaperEvaluation | None = None
