"""The ``method:`` and ``paper:`` sections of a ``robust_deterministic`` spec (Kang et al.'s values)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, PositiveFloat, model_validator

from servosynth.spec_base import StrictModel, VectorOrMatrix


class TaskSpec(StrictModel):
    waypoints: list[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        min_length=2, description="joint angles (θ1, θ2) of each waypoint, rad"
    )
    durations: list[PositiveFloat] = Field(description="move/dwell durations, one per move, s")
    t_pick: float | None = Field(None, ge=0, description="payload picked up, s (none: held throughout)")
    t_place: float | None = Field(None, ge=0, description="payload put down, s (none: held to the end)")

    @model_validator(mode="after")
    def _timeline(self):
        moves = len(self.waypoints) - 1
        if len(self.durations) != moves:
            raise ValueError(
                f"durations: one per move, {moves} between {len(self.waypoints)} waypoints, "
                f"got {len(self.durations)}"
            )
        total = sum(self.durations)
        for name in ("t_pick", "t_place"):
            t = getattr(self, name)
            if t is not None and t > total:
                raise ValueError(f"{name}: {t:g} s is after the task ends ({total:g} s)")
        if self.t_place is not None and self.t_pick is None:
            raise ValueError("t_place: a payload is placed only after it is picked: give t_pick too")
        if self.t_place is not None and not self.t_pick < self.t_place:
            raise ValueError(f"t_place: must be after t_pick ({self.t_pick:g} s), got {self.t_place:g} s")
        return self


class MuSimSpec(StrictModel):
    lo: float = Field(2.0, gt=0, description="scale of μ expected stable")
    hi: float = Field(8.0, gt=0, description="scale of μ expected unstable")
    steps: int = Field(3, ge=0, le=10, description="geometric bisection steps")

    @model_validator(mode="after")
    def _bracket(self):
        if not self.lo < self.hi:
            raise ValueError(f"hi: must be above lo ({self.lo:g}), got {self.hi:g}")
        return self


class RobustDeterministicSpec(StrictModel):
    """Riccati-based robust deterministic control, eqs (3.7)-(3.12)."""

    kind: Literal["robust_deterministic"]
    Q: VectorOrMatrix = Field(description="weight on x = [θ errors, ω errors] (eq 4.13 order)")
    gamma0: float = Field(gt=0)
    gamma1: float = Field(gt=0)
    epsilon: float = Field(gt=0)
    rho: float = Field(ge=0)
    computational_delay: float = Field(0.0, ge=0, description="digital version only, s")
    theta2_grid: int = Field(
        7, ge=2, le=91, description="θ2 points in [0, π] for frozen-configuration checks"
    )
    task: TaskSpec
    mu_star_simulation: MuSimSpec | None = Field(default_factory=MuSimSpec)


class DesignParameters(StrictModel):
    Q: VectorOrMatrix = Field(description="a diagonal of 4 or a 4x4 matrix")
    gamma0: float = Field(gt=0)
    gamma1: float = Field(gt=0)
    epsilon: float = Field(gt=0)
    rho: float = Field(ge=0)
    sample_time: float | None = Field(None, gt=0, description="s")
    computational_delay: float | None = Field(None, ge=0, description="s")


class RobustDeterministicPaper(StrictModel):
    """Values Kang, Horowitz and Leitmann print for the Berkeley/NSK arm."""

    mu: float | None = Field(None, gt=0, description="s, the real arm's singular-perturbation parameter")
    Gamma_star_lower: float | None = Field(None, gt=0, description="lower end of Γ*")
    Gamma_star_tolerance: float = Field(0.10, gt=0, description="relative tolerance on the lower end of Γ*")
    mu_star_stable_scale: float | None = Field(None, gt=0, description="μ scale shown stable (Fig. 5)")
    mu_star_unstable_scale: float | None = Field(None, gt=0, description="μ scale shown unstable (Fig. 5)")
    continuous_design: DesignParameters | None = None
    discrete_design: DesignParameters | None = None
    payload_max: float | None = Field(None, ge=0, description="kg, stable for payloads 0 ... payload_max")
