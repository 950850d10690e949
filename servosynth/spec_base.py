"""Shared pydantic base for spec models: strict (unknown keys are errors) and immutable."""

from __future__ import annotations

import re
from typing import Annotated, ClassVar, Union

import numpy as np
from pydantic import (
    AliasChoices,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    create_model,
    model_validator,
)


class StrictModel(BaseModel):
    # aliases name YAML keys that clash with a method of the model (``parameters`` of a plant section);
    # NaN and inf are refused in every number (``.nan`` in YAML is a typo, never a design value)
    model_config = ConfigDict(extra="forbid", frozen=True, serialize_by_alias=True, allow_inf_nan=False)


VECTOR_TAG, MATRIX_TAG = "list of numbers", "list of rows"
"""Branch names of :data:`VectorOrMatrix` (left out of error locations: they are not fields)."""


def _shape(value) -> str:
    rows = isinstance(value, list | tuple) and value and all(isinstance(r, list | tuple) for r in value)
    return MATRIX_TAG if rows else VECTOR_TAG


VectorOrMatrix = Annotated[
    Union[Annotated[list[float], Tag(VECTOR_TAG)], Annotated[list[list[float]], Tag(MATRIX_TAG)]],  # noqa: UP007
    Discriminator(_shape),
]
"""A list of numbers or a list of rows; an error names the entry, e.g. ``method.Q[2]``, not both forms."""


class Requirements(StrictModel):
    """Design requirements. Any subset; each is checked where the method can evaluate it."""

    bounds: ClassVar[dict[str, str]] = {
        "max_sensitivity": "sensitivity_peak",
        "min_gain_margin_db": "gain_margin_db",
        "min_phase_margin_deg": "phase_margin_deg",
    }
    """The quantity a requirement bounds where the requirement is not named after it: a plant-set
    design's per-plant checks are written to JSON under the quantity's name."""

    settling_time: float | None = Field(None, gt=0, description="2 % settling time limit of a step, s")
    overshoot: float | None = Field(None, ge=0, description="step overshoot limit, fraction (0.2 = 20 %)")
    steady_state_error: float | None = Field(
        None, ge=0, description="limit on |steady-state error| for step and ramp, output units"
    )
    limit_cycle_amplitude: float | None = Field(
        None, ge=0, description="largest acceptable limit-cycle amplitude of the output, output units"
    )
    peak_effort: float | None = Field(None, gt=0, description="limit on |u| peak, input units")
    max_sensitivity: float | None = Field(
        None,
        gt=1,
        description="bound on the sensitivity peak max|1/(1+L)| of the loop broken at the plant input",
    )
    min_gain_margin_db: float | None = Field(None, gt=0, description="gain margin at the plant input, dB")
    min_phase_margin_deg: float | None = Field(
        None, gt=0, lt=90, description="phase margin at the plant input, degrees"
    )


_VERIFICATION_DOC = """\
Scenarios of ``servosynth verify`` for single-joint sampled loops and their signal chain (SI units).

The chain, in order each sample: sensor lag, sensor noise, ADC step, controller (its command is what
a bench logs), DAC step, play (backlash), amplifier dead band, saturation, computational delay; a PWM
bridge in coast mode (``pwm_coast``, ``pwm_supply``) then scales the back-EMF with the duty.
"""

# the scenario fields around the chain's; the chain's fields are generated from its stages
_SCENARIO_HEAD = {
    "step": (float, Field(0.2, description="step reference amplitude, output units (paper: 0.2 V)")),
    "ramp_slope": (float, Field(0.05, description="ramp reference slope, output units/s (paper: 0.05 V/s)")),
    "t_final": (float, Field(60.0, gt=0, description="simulated time per scenario, s")),
}
_SCENARIO_TAIL = {
    "tail_fraction": (
        float,
        Field(0.3, gt=0, le=1, description="tail of the run checked for a limit cycle"),
    ),
}
# the order the section lists the chain's fields in (the schema and the generated reference keep it);
# a field not named here follows these, in signal order
_SECTION_ORDER = (
    "disturbance",
    "saturation",
    "dac_step",
    "adc_step",
    "sensor_noise",
    "noise_seed",
    "computational_delay",
    "sensor_lag",
    "dead_zone",
    "backlash",
    "friction",
    "pwm_coast",
    "pwm_supply",
)


def _section_field(p) -> tuple:
    """``(annotation, FieldInfo)`` of the chain field ``p`` in the spec's section."""
    kw = {"description": p.description}
    if p.lower is not None:
        kw["gt" if p.strict else "ge"] = p.lower
    if p.upper is not None:
        kw["le"] = p.upper
    if p.aliases:
        kw["validation_alias"] = AliasChoices(p.name, *p.aliases)
    default = p.default if p.section_default is ... else p.section_default
    return (p.type if p.section_type is None else p.section_type), Field(default, **kw)


def _chain_fields(params) -> dict:
    rank = {n: i for i, n in enumerate(_SECTION_ORDER)}
    ordered = sorted((p for p in params if p.in_spec), key=lambda p: rank.get(p.name, len(rank)))
    return {p.name: _section_field(p) for p in ordered}


class _VerificationSection(StrictModel):
    """What the generated section adds to its fields: the cross-field rules of the chain and its options."""

    @model_validator(mode="after")
    def _needed_fields(self):
        from servosynth.verification.sampled import chain

        for p in chain.params():
            if p.in_spec and p.needs and getattr(self, p.name, None) and getattr(self, p.needs[0]) is None:
                raise ValueError(f"{p.needs[0]}: needed when {p.name} > 0 ({p.needs[1]})")
        return self

    def loop_options(self):
        """The simulator's :class:`~servosynth.verification.sampled.LoopOptions` of this section."""
        from servosynth.verification.sampled import LoopOptions

        return LoopOptions.from_mapping(self.model_dump())


def _verification_spec():
    from servosynth.verification.sampled import chain

    params = tuple(p for s in chain.bundled() for p in s.params)
    return create_model(
        "VerificationSpec",
        __base__=_VerificationSection,
        __module__=__name__,
        __doc__=_VERIFICATION_DOC,
        **_SCENARIO_HEAD,
        **_chain_fields(params),
        **_SCENARIO_TAIL,
    )


VerificationSpec = _verification_spec()
_SECTIONS: dict[tuple, type] = {}


def verification_section():
    """The spec's ``verification`` section for the chain as it is: :data:`VerificationSpec`, or a
    subclass with the fields of the stages registered at run time
    (:func:`servosynth.verification.sampled.chain.register`)."""
    from servosynth.verification.sampled import chain

    extra = tuple(p for s in chain.stages() if s not in chain.bundled() for p in s.params if p.in_spec)
    if not extra:
        return VerificationSpec
    if extra not in _SECTIONS:
        _SECTIONS[extra] = create_model(
            "VerificationSpec",
            __base__=VerificationSpec,
            __module__=__name__,
            __doc__=_VERIFICATION_DOC,
            **_chain_fields(extra),
        )
    return _SECTIONS[extra]


_IDENTIFIER = re.compile(r"[A-Za-z_]\w*")


def key_path(parent: str, key) -> str:
    """``parent.key``, or ``parent['a key']`` for a key that is not a plain name (one line, unambiguous)."""
    if isinstance(key, int):
        return f"{parent}[{key}]"
    if isinstance(key, str) and _IDENTIFIER.fullmatch(key):
        return f"{parent}.{key}" if parent else key
    return f"{parent}[{str(key)!r}]"


def check_overrides(values: dict, known, *, may_be_zero=(), may_be_negative=(), positive=True) -> dict:
    """Parameter overrides of a bundled plant: every key a known parameter, values physical.

    Messages start with the key (``"Jx: unknown parameter ..."``), so the error names
    ``plant.parameters.Jx``.
    """
    for k, val in values.items():
        if k not in known:
            raise ValueError(f"{key_path('', k)}: unknown parameter; known: {', '.join(sorted(known))}")
        if positive and k not in may_be_negative and (val < 0 or (val == 0 and k not in may_be_zero)):
            raise ValueError(f"{key_path('', k)}: must be positive, got {val:g}")
    return values


def as_array(value, name: str) -> np.ndarray:
    """``value`` as a float array; rows of unequal length are an error naming ``name``."""
    if isinstance(value, list | tuple) and any(isinstance(r, list | tuple) for r in value):
        lengths = [len(r) if isinstance(r, list | tuple) else None for r in value]
        if None in lengths:
            raise ValueError(f"{name}: mixes numbers and rows")
        if len(set(lengths)) > 1:
            i = next(i for i, n in enumerate(lengths) if n != lengths[0])
            raise ValueError(
                f"{name}: rows must have equal length "
                f"(row {i} has {lengths[i]} entries, row 0 has {lengths[0]})"
            )
    arr = np.asarray(value, float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: has non-finite entries")
    return arr


def as_matrix(value, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A diagonal given as a list or a full matrix given as a list of rows."""
    arr = as_array(value, name)
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name}: must be a diagonal list or a square matrix")
    if shape is not None and arr.shape != shape:
        got = f"a diagonal of {len(value)}" if np.ndim(value) == 1 else f"{arr.shape[0]}x{arr.shape[1]}"
        raise ValueError(
            f"{name}: must be {shape[0]}x{shape[1]} (or a diagonal of {shape[0]}) for this plant and "
            f"structure, got {got}"
        )
    return arr


def check_psd(M: np.ndarray, name: str) -> None:
    if not np.allclose(M, M.T, atol=1e-12 * max(1.0, np.abs(M).max())):
        raise ValueError(f"{name}: must be symmetric")
    lam = np.linalg.eigvalsh(M)
    if lam.min() < -1e-10 * max(1.0, abs(lam).max()):
        raise ValueError(f"{name}: must be positive semidefinite (smallest eigenvalue {lam.min():.3g})")
