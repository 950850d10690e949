"""Results of a plant-set design: per-plant checks, binding constraints, the design, the Pareto front."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from servosynth.synthesis.delayed_output import DelayedOutputController


@dataclass(frozen=True)
class RequirementCheck:
    """``value`` against ``limit``: an upper limit (``kind="max"``, passed when ``value <= limit``)
    or a lower one (``kind="min"``, e.g. a margin); units as the requirement."""

    value: float
    limit: float
    passed: bool
    kind: Literal["max", "min"] = "max"

    def as_dict(self) -> dict:
        return {"value": self.value, "limit": self.limit, "pass": self.passed}


@dataclass(frozen=True)
class PlantReport:
    """One plant of the set at the design's gains.

    Attributes
    ----------
    label, parameters
        From the :class:`~servosynth.synthesis.plant_set_design.plant_set.PlantSet`.
    cost : float
        ``J`` of eq (8) at this plant.
    spectral_radius : float
        Of the sampled closed loop (plant, integrators, delay line).
    requirements : dict of str to RequirementCheck
        By the requirement's name (:class:`~.constraints.DesignConstraints`): ``spectral_radius``,
        ``overshoot`` (fraction), ``settling_time`` (s, linear sampled loop, interpolated band exit),
        ``predicted_limit_cycle_amplitude`` (output units), ``max_sensitivity``,
        ``min_gain_margin_db`` (dB) and ``min_phase_margin_deg`` (deg), as asked.
    predicted_limit_cycle : dict or None
        ``{omega (rad/s), M1 (output units)}`` of the largest stable predicted limit cycle (None if
        none or the plant has no friction element ``cut``).
    margins : dict
        Of the loop broken at the plant input
        (:func:`~servosynth.synthesis.plant_set_design.figures.input_loop_margins`): ``gain_margin_db``,
        ``phase_margin_deg``, their crossover frequencies (rad/s), ``sensitivity_peak``.
    """

    label: str
    parameters: dict
    cost: float
    spectral_radius: float
    requirements: dict
    predicted_limit_cycle: dict | None
    margins: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements.values())

    def as_dict(self) -> dict:
        return {
            "label": self.label,
            "parameters": dict(self.parameters),
            "cost": self.cost,
            "spectral_radius": self.spectral_radius,
            "requirements": {k: r.as_dict() for k, r in self.requirements.items()},
            "predicted_limit_cycle": self.predicted_limit_cycle,
            "margins": dict(self.margins),
        }


@dataclass(frozen=True)
class Binding:
    """A constraint the optimum leans on: its multiplier (per unit of the scaled row) and where."""

    requirement: str
    plant: str
    multiplier: float
    where: str

    def as_dict(self) -> dict:
        return {
            "requirement": self.requirement,
            "plant": self.plant,
            "multiplier": self.multiplier,
            "where": self.where,
        }


@dataclass(frozen=True)
class PlantSetResult:
    """Outcome of :meth:`~servosynth.synthesis.plant_set_design.problem.PlantSetProblem.solve`.

    ``success`` means IPOPT converged (``status``) *and* every requirement holds at every plant
    (``feasible``). An infeasible result carries the best compromise found by the elastic problem
    (``compromise=True``): its gains minimise the total violation, ``binding`` names the
    requirements that cause it and ``verdict`` says it in words.
    """

    controller: DelayedOutputController
    objective: str
    objective_value: float
    plants: tuple[PlantReport, ...]
    worst_plant: str
    feasible: bool
    success: bool
    compromise: bool
    status: str
    iterations: int
    binding: tuple[Binding, ...]
    gradient_norm: float
    lagrangian_gradient_norm: float
    verdict: str
    wall_time_s: float
    n_starts: int
    n_converged: int
    starts: tuple[dict, ...] = field(default=(), repr=False)

    @property
    def gains(self) -> dict[str, float]:
        return self.controller.gains_dict()

    def plant(self, label: str) -> PlantReport:
        return next(p for p in self.plants if p.label == label)

    def as_dict(self) -> dict:
        return {
            "gains": self.gains,
            "objective": self.objective,
            "objective_value": self.objective_value,
            "worst_plant": self.worst_plant,
            "feasible": self.feasible,
            "success": self.success,
            "compromise": self.compromise,
            "verdict": self.verdict,
            "plant_set": [p.as_dict() for p in self.plants],
            "binding": [b.as_dict() for b in self.binding],
            "solver": {
                "name": "ipopt",
                "status": self.status,
                "iterations": self.iterations,
                "gradient_norm": self.gradient_norm,
                "lagrangian_gradient_norm": self.lagrangian_gradient_norm,
                "n_starts": self.n_starts,
                "n_converged": self.n_converged,
                "wall_time_s": self.wall_time_s,
            },
        }


@dataclass(frozen=True)
class ParetoPoint:
    """One design of the front: the bound on the worst predicted ``M1`` it was solved with (None at
    the cost-optimal end), its worst-case (or mean) cost and worst ``M1``."""

    M1_bound: float | None
    objective_value: float
    worst_M1: float
    result: PlantSetResult

    @property
    def gains(self) -> dict[str, float]:
        return self.result.gains


@dataclass(frozen=True)
class ParetoFront:
    """Cost against worst predicted limit-cycle amplitude, from the cost optimum to the smallest
    ``M1`` the requirements allow
    (:meth:`~servosynth.synthesis.plant_set_design.problem.PlantSetProblem.pareto`)."""

    points: tuple[ParetoPoint, ...]
    wall_time_s: float
    note: str = ""
    """Why the front is shorter than asked, or how its far end was found (empty: nothing to say)."""

    def table(self) -> list[dict]:
        return [
            {
                "M1_bound": p.M1_bound,
                "objective_value": p.objective_value,
                "worst_M1": p.worst_M1,
                "success": p.result.success,
                "status": p.result.status,
                "gains": p.gains,
            }
            for p in self.points
        ]

    def plot(self, ax=None):
        """Cost against worst predicted ``M1``."""
        import matplotlib.pyplot as plt

        fig = ax.figure if ax is not None else plt.figure(figsize=(6, 4))
        ax = ax or fig.add_subplot()
        ok = [p for p in self.points if p.result.success]
        ax.plot([p.worst_M1 for p in ok], [p.objective_value for p in ok], "o-")
        ax.set_xlabel("worst predicted limit-cycle amplitude M1")
        ax.set_ylabel("cost")
        ax.set_title("Pareto front: cost against predicted limit cycle")
        return fig
