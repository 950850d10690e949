"""The ``method:`` and ``paper:`` sections of a ``delayed_output_lq`` spec (Kim's design and paper values)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from servosynth.spec_base import StrictModel, VectorOrMatrix


class PlantVariant(StrictModel):
    """A variant of a linear plant: A, B and/or C replaced, the rest (friction, disturbance) kept."""

    label: str | None = None
    A: list[list[float]] | None = None
    B: list[float] | list[list[float]] | None = None
    C: list[float] | list[list[float]] | None = None


class PlantSetSpec(StrictModel):
    """The plants one design must serve: a parameter of the plant over a range, or variants of A, B, C."""

    parameter: str | None = Field(
        None,
        description="a parameter of the plant section (`servosynth sweep SPEC --list-factors` lists "
        "the factors; the plant's parameters are e.g. J for Kim, inertia_scale.<name> for a linear plant)",
    )
    scale: tuple[float, float] | None = Field(None, description="multiples of the parameter's spec value")
    range: tuple[float, float] | None = Field(None, description="the parameter's range in its own unit")
    values: list[float] | None = Field(None, min_length=1, description="the parameter's values")
    n: int = Field(3, ge=2, le=50, description="samples of a scale or range: both ends and the interior")
    variants: list[PlantVariant] | None = Field(None, min_length=1)
    include_nominal: bool = Field(True, description="with variants: the spec's plant as the first member")

    @model_validator(mode="after")
    def _one_shape(self):
        if (self.parameter is None) == (self.variants is None):
            raise ValueError("give either parameter (with scale, range or values) or variants")
        if self.parameter is not None:
            given = [k for k in ("scale", "range", "values") if getattr(self, k) is not None]
            if len(given) != 1:
                raise ValueError("with parameter, give exactly one of scale, range, values")
        return self


class DelayedOutputLQSpec(StrictModel):
    """Delayed-output feedback with discrete error integrators, gains minimising eq (8)."""

    kind: Literal["delayed_output_lq"]
    h: int = Field(2, ge=1, description="basic delay between fed-back output samples, samples")
    n_delays: int = Field(3, ge=0, le=20, description="delayed samples fed back besides y(k)")
    integrators: int = Field(2, ge=1, le=3, description="discrete error integrators (1 step, 2 ramp)")
    Q: VectorOrMatrix = Field(description="weight on (x, integrators): a diagonal list or a full PSD matrix")
    R: float = Field(1.0, gt=0, description="weight on u^2")
    initial_condition: Literal["literal", "relaxed"] = Field(
        "literal",
        description="literal: eq (9), y = 1, all else 0 (spring stretched); relaxed: plant at rest at y = 1",
    )
    max_spectral_radius: float | None = Field(
        None,
        gt=0,
        lt=1,
        description="bound on the closed-loop spectral radius; default exp(-4T/settling_time), else 0.99",
    )
    n_starts: int = Field(4, ge=1, le=200, description="IPOPT multi-start count")
    seed: int = Field(0, ge=0, description="seed of the multi-start generator")
    max_iter: int = Field(300, ge=1, le=100_000, description="IPOPT iteration limit per start")
    requirements_as_constraints: bool = Field(
        True,
        description="impose the spec's requirements (overshoot, settling time, margins) on the design at "
        "every plant; false: the plain minimum of the cost (8) under the spectral-radius bound, as Kim",
    )
    plant_set: PlantSetSpec | None = Field(None, description="design for these plants at once")
    objective: Literal["worst", "mean"] = Field("worst", description="of the cost (8) over the plant set")
    max_limit_cycle_amplitude: float | None = Field(
        None,
        gt=0,
        description="bound on the predicted (describing-function) limit-cycle amplitude M1 at "
        "every plant, output units",
    )
    limit_cycle_element: str | None = Field(
        None,
        description="the friction element the describing function cuts the loop at (default: every "
        "friction element of the plant, the bound holding at each)",
    )
    pareto: int = Field(
        0,
        ge=0,
        le=20,
        description="points of the front of cost against predicted M1 that synth also "
        "computes (0: none; `synth --pareto N` overrides)",
    )


class DescribingFunctionValues(StrictModel):
    omega: float = Field(gt=0, description="rad/s")
    M_volts: float = Field(gt=0, description="friction-element torque amplitude in motor volts, M R / Kt")
    M1: float = Field(gt=0, description="output amplitude, output units")


class MeasuredValues(StrictModel):
    omega: float | None = Field(None, gt=0, description="rad/s (None: not printed or a misprint)")
    M1: float = Field(ge=0, description="output amplitude, output units (0: no limit cycle)")


class Table1Row(StrictModel):
    gains: dict[str, float]
    describing_function: DescribingFunctionValues
    actual_system: MeasuredValues | None = None


class PrintedZOH(StrictModel):
    Phi: list[list[float]] = Field(description="printed e^{AT}")
    Gamma: list[float] = Field(description="printed ZOH input column")
    misprinted_columns: list[Annotated[int, Field(ge=1)]] = Field(
        default_factory=lambda: [4], description="1-based columns of Phi known to be misprinted"
    )
    tolerance: float = Field(0.0015, gt=0, description="absolute, the print precision of the other entries")


class DelayedOutputPaper(StrictModel):
    """Values Kim's paper prints: the gains of eq (11) and Table 1 (gain sets, DF and measured cycles)."""

    gains: dict[str, float] | None = Field(None, description="eq (11)")
    eq5: PrintedZOH | None = Field(None, description="eq (5): the printed ZOH of the plant at sample_time")
    table1: dict[str, Table1Row] = Field(default_factory=dict)
    friction_element: str = Field(
        "motor", description="friction element Table 1's describing function cuts the loop at"
    )
    describing_function_tolerance: float = Field(
        0.05, gt=0, description="relative tolerance of the reproduced Table 1 DF columns"
    )
