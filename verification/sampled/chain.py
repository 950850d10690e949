"""The signal chain around the digital controller, defined once as data: each stage's fields and behaviour.

Each sample ``k`` a bench's loop runs through these points, in order::

    y -> [sensor] -> sampler -> [sample] -> controller -> [command] -> log point -> [amplifier]
      -> [hold] (ZOH, delayed) -> [bridge] -> [plant]

A :class:`Stage` declares its fields (:class:`Param`: name, type, default, bounds, unit, description)
and the point it sits at. The stages at the algebraic points (``sample``, ``command``, ``amplifier``)
carry their behaviour too, ``step(ops, x, state, k) -> (x, state)``, written once for one run (``ops``
is :data:`SCALAR`, plain floats) and for many (:data:`ARRAY`, numpy arrays of shape (runs,) or of a
whole record); :class:`Pipe` and :func:`apply_sequence` run them for the scalar simulation, the
lockstep batch and the discrepancy replays alike. The stages at the other points act in the dynamics
(the sensor lag is a state, the hold is timing, the bridge and the plant change the generator) and are
implemented by the simulator; they are declared here so that their fields are generated with the rest.

:class:`~servosynth.verification.sampled.options.LoopOptions` (the simulator's options) and the spec's
``verification`` section are generated from :func:`stages`; :func:`register` adds a stage at run time.
A new loop-side effect is one stage declared here (or registered) and, for a diagnosis to fit it, its
candidate: one module of :mod:`servosynth.verification.discrepancy.effects`. A stage at the ``sample``
point is replayed by the closed-loop replay only (the plant replay compares the record's output as it
is); one at the ``amplifier`` point by both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

POINTS = ("sensor", "sample", "command", "amplifier", "hold", "bridge", "plant")
"""Where a stage sits, in signal order: before the sampler (continuous time), on the sampled output, on
the controller's command before the point where a bench logs it, after that point before the hold, the
hold's timing, the power bridge, the plant."""

ALGEBRAIC = ("sample", "command", "amplifier")
"""The points whose stages act on one value per sample (and carry their ``step``)."""


class _ScalarOps:
    """Elementary operations on plain floats: one run's per-sample chain without array overhead."""

    abs = staticmethod(abs)
    minimum = staticmethod(min)
    maximum = staticmethod(max)
    copysign = staticmethod(math.copysign)

    @staticmethod
    def round(x):
        # numpy's rule for inf and nan (returned as they are), Python's round-half-even otherwise
        return round(x) if math.isfinite(x) else x

    @staticmethod
    def where(cond, a, b):
        return a if cond else b


class _ArrayOps:
    """The same operations on numpy arrays (many runs, or a whole record at once)."""

    abs = staticmethod(np.abs)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    copysign = staticmethod(np.copysign)
    round = staticmethod(np.round)
    where = staticmethod(np.where)


SCALAR = _ScalarOps()
ARRAY = _ArrayOps()


@dataclass(frozen=True)
class Param:
    """One field of a stage: of :class:`~servosynth.verification.sampled.options.LoopOptions` and, unless
    ``in_spec`` is False, of the spec's ``verification`` section.

    ``description`` is the one line the spec's schema shows (with the unit); ``details`` adds what the
    options' docstring says beyond it. Bounds: ``value >= lower`` (``> lower`` when ``strict``) and
    ``value <= upper``; a default of None means the field may be absent. ``needs`` names a field that a
    nonzero value requires, and what that field is. ``section_type`` and ``section_default`` are the
    section's where they differ from the options' (the section states absent play as null).
    """

    name: str
    type: object
    default: object
    unit: str
    description: str
    details: str = ""
    lower: float | None = None
    strict: bool = False
    upper: float | None = None
    needs: tuple[str, str] | None = None
    aliases: tuple[str, ...] = ()
    in_spec: bool = True
    section_type: object = None
    section_default: object = ...
    doc_type: str = ""

    @property
    def optional(self) -> bool:
        return self.default is None

    def check(self, value, owner: str = "LoopOptions") -> None:
        """ValueError naming ``owner.name`` when ``value`` is outside the bounds."""
        if self.lower is None and self.upper is None:
            return
        if value is None and self.optional:
            return
        if self.lower is not None:
            op = ">" if self.strict else ">="
            ok = value is not None and np.isfinite(value)
            ok = ok and (value > self.lower if self.strict else value >= self.lower)
            if not ok:
                absent = "None or " if self.optional else ""
                raise ValueError(
                    f"{owner}.{self.name} must be {absent}finite and {op} {self.lower:g}, got {value}"
                )
        if self.upper is not None and value > self.upper:
            raise ValueError(f"{owner}.{self.name} must be at most {self.upper:g}, got {value}")


@dataclass(frozen=True)
class Start:
    """What a stage's state starts from: the record length, the runs (None: one run, plain floats), the
    input the chain has rested at before the first sample, and the sample time (s)."""

    n_samples: int
    runs: int | None = None
    rest: float = 0.0
    T: float = 0.0


@dataclass(frozen=True)
class Stage:
    """One element of the signal chain: its fields, where it sits and (at an algebraic point) its behaviour.

    ``start(values, start) -> state`` gives the state before the first sample from the stage's field
    values (default: the one value itself); ``step(ops, x, state, k) -> (x, state)`` acts on sample ``k``.
    ``stateful``: the state carries from sample to sample (a record is then applied sample by sample).
    ``active(values)``: whether the stage acts (default: its first field is set and nonzero).
    """

    name: str
    at: str
    params: tuple[Param, ...]
    step: Callable | None = None
    start: Callable | None = None
    stateful: bool = False
    active: Callable | None = None

    def __post_init__(self):
        if self.at not in POINTS:
            raise ValueError(f"stage {self.name!r}: at must be one of {', '.join(POINTS)}, got {self.at!r}")
        if (self.at in ALGEBRAIC) != (self.step is not None):
            raise ValueError(f"stage {self.name!r}: a stage at {', '.join(ALGEBRAIC)} has a step, no other")

    def values(self, loop) -> tuple:
        return tuple(getattr(loop, p.name) for p in self.params)

    def acts(self, loop) -> bool:
        v = self.values(loop)
        if self.active is not None:
            return bool(self.active(v))
        return v[0] is not None and v[0] != 0

    def initial(self, loop, start: Start):
        v = self.values(loop)
        return self.start(v, start) if self.start is not None else v[0]


# ---- behaviours of the bundled algebraic stages (ops: SCALAR or ARRAY)


def _noise_start(v, s: Start):
    sigma, seed = v
    if s.runs is None:
        return sigma * np.random.default_rng(seed).standard_normal(s.n_samples)
    return sigma * np.stack(
        [np.random.default_rng(seed + r).standard_normal(s.n_samples) for r in range(s.runs)], axis=1
    )


def _add_noise(ops, x, seq, k):
    return x + seq[k], seq


def _quantise(ops, x, step, k):
    return ops.round(x / step) * step, step


def _offset(ops, x, c, k):
    return x + c, c


def _play_start(v, s: Start):
    return 0.5 * v[0], s.rest  # half width, the play's output


def _play(ops, x, state, k):
    h, out = state
    out = ops.minimum(ops.maximum(out, x - h), x + h)
    return out, (h, out)


def _dead_band(ops, x, dz, k):
    return ops.where(ops.abs(x) <= dz, 0.0, x - ops.copysign(dz, x)), dz


def _saturate(ops, x, limit, k):
    return ops.minimum(ops.maximum(x, -limit), limit), limit


_SUPPLY = "the bridge's supply, input units"

_BUNDLED = (
    Stage(
        "sensor lag",
        "sensor",
        (
            Param(
                "sensor_lag",
                float | None,
                None,
                "s",
                "first-order sensor time constant, s",
                "Time constant of a first-order lag between ``y`` and the sampler.",
                lower=0,
                strict=True,
            ),
        ),
    ),
    Stage(
        "sensor noise",
        "sample",
        (
            Param(
                "sensor_noise",
                float,
                0.0,
                "output units",
                "standard deviation of white noise on the sampled output, output units",
                "White and Gaussian; it goes through the controller, as on a bench.",
                lower=0,
            ),
            Param(
                "noise_seed",
                int,
                0,
                "-",
                "seed of the sensor-noise stream",
                "The same seed gives the same run; run ``r`` of a batch draws from ``noise_seed + r``.",
                lower=0,
            ),
        ),
        step=_add_noise,
        start=_noise_start,
    ),
    Stage(
        "ADC",
        "sample",
        (
            Param(
                "adc_step",
                float | None,
                None,
                "output units",
                "ADC step of the measured output, output units",
                lower=0,
                strict=True,
            ),
        ),
        step=_quantise,
    ),
    Stage(
        "DAC",
        "command",
        (
            Param(
                "dac_step",
                float | None,
                None,
                "input units",
                "DAC step of the command, input units (`quantization` is accepted as its old name)",
                "Before the log point: a bench logs the quantised command.",
                lower=0,
                strict=True,
                aliases=("quantization",),
            ),
        ),
        step=_quantise,
    ),
    Stage(
        "command offset",
        "amplifier",
        (
            Param(
                "command_offset",
                float,
                0.0,
                "input units",
                "constant added to the command at the amplifier input, input units",
                "An amplifier or DAC zero error; a diagnosis fits it, a spec does not state it.",
                in_spec=False,
            ),
        ),
        step=_offset,
    ),
    Stage(
        "play",
        "amplifier",
        (
            Param(
                "backlash",
                float,
                0.0,
                "input units",
                "play width between command and amplifier, input units",
                "The output moves only when the input leaves the band ``out +- backlash/2``.",
                lower=0,
                section_type=float | None,
                section_default=None,
            ),
        ),
        step=_play,
        start=_play_start,
        stateful=True,
    ),
    Stage(
        "dead band",
        "amplifier",
        (
            Param(
                "dead_zone",
                float,
                0.0,
                "input units",
                "amplifier dead band half-width, input units",
                "``|u| <= dead_zone`` gives 0, beyond it ``u - dead_zone sign(u)``.",
                lower=0,
                section_type=float | None,
                section_default=None,
            ),
        ),
        step=_dead_band,
    ),
    Stage(
        "saturation",
        "amplifier",
        (
            Param(
                "saturation",
                float | None,
                None,
                "input units",
                "amplifier limit |u|, input units",
                lower=0,
                strict=True,
            ),
        ),
        step=_saturate,
    ),
    Stage(
        "computational delay",
        "hold",
        (
            Param(
                "computational_delay",
                float,
                0.0,
                "s",
                "delay from sample to command, s",
                "In ``[0, T)``: the previous command is held until ``kT + computational_delay``.",
                lower=0,
            ),
        ),
    ),
    Stage(
        "PWM coast",
        "bridge",
        (
            Param(
                "pwm_coast",
                float,
                0.0,
                "-",
                "fraction of each PWM off-time an H-bridge in coast (fast-decay) mode carries no current "
                "(the back-EMF then acts only while it conducts); 0: continuous current. The input must be "
                "the bridge's mean voltage driving a motor speed (armature inductance neglected), whose "
                "damping in A is all taken as back-EMF",
                "The mean armature voltage is then ``D Vs + pwm_coast (1 - D) Ke v`` for duty "
                "``D = min(|u| / pwm_supply, 1)`` instead of the command ``u = D Vs``, with "
                "``Ke = -A[j, j] / B[j]`` the back-EMF constant of the state ``j`` the input drives.",
                lower=0,
                upper=1,
                needs=("pwm_supply", _SUPPLY),
            ),
            Param(
                "pwm_supply",
                float | None,
                None,
                "input units",
                "the PWM bridge's supply, input units",
                "A command above it is full duty, ``D = 1``; the command itself is limited by "
                "``saturation``, not here.",
                lower=0,
                strict=True,
            ),
        ),
    ),
    Stage(
        "disturbance",
        "plant",
        (
            Param(
                "disturbance",
                object,
                0.0,
                "N·m",
                "constant disturbance torque, N·m",
                "Torque ``d(t)`` through the plant's ``E_disturbance``: a float, a Step or Ramp reference, "
                "or a callable (which needs the :class:`~servosynth.verification.sampled.Stiff` solver, "
                "chosen automatically). The spec states a constant.",
                section_type=float,
                doc_type="float, Step, Ramp or callable",
            ),
        ),
    ),
    Stage(
        "friction",
        "plant",
        (
            Param(
                "friction",
                bool,
                True,
                "-",
                "simulate the plant's Coulomb friction",
                "False simulates the plant without its friction elements.",
            ),
        ),
    ),
)

_STAGES: list[Stage] = list(_BUNDLED)
_PARAMS: tuple[Param, ...] | None = None
_listeners: list[Callable[[], None]] = []


def stages(at: tuple[str, ...] | None = None) -> tuple[Stage, ...]:
    """The chain's stages in signal order (those at the points ``at``, or all)."""
    return tuple(s for s in _STAGES if at is None or s.at in at)


def params() -> tuple[Param, ...]:
    """Every field of the chain, in signal order."""
    global _PARAMS
    if _PARAMS is None:
        _PARAMS = tuple(p for s in _STAGES for p in s.params)
    return _PARAMS


def bundled() -> tuple[Stage, ...]:
    """The stages this package defines (the others were added by :func:`register`)."""
    return _BUNDLED


def register(stage: Stage, after: str | None = None) -> None:
    """Add ``stage`` to the chain: after the stage named ``after``, by default after the last stage at its
    point. Its fields become fields of the options and of the spec's section (the spec model is assembled
    again once told so: ``servosynth.spec.registry_changed()``)."""
    taken = {p.name for p in params()}
    clash = [p.name for p in stage.params if p.name in taken]
    if clash or any(s.name == stage.name for s in _STAGES):
        raise ValueError(f"stage {stage.name!r}: name or field already in the chain ({', '.join(clash)})")
    if after is None:
        order = POINTS.index(stage.at)
        i = max((j + 1 for j, s in enumerate(_STAGES) if POINTS.index(s.at) <= order), default=0)
    else:
        names = [s.name for s in _STAGES]
        if after not in names:
            raise ValueError(f"register: no stage {after!r} in the chain")
        i = names.index(after) + 1
    _STAGES.insert(i, stage)
    _changed()


def unregister(name: str) -> None:
    """Remove a stage :func:`register` added."""
    if any(s.name == name for s in _BUNDLED):
        raise ValueError(f"stage {name!r} is part of the bundled chain")
    _STAGES[:] = [s for s in _STAGES if s.name != name]
    _changed()


def on_change(fn: Callable[[], None]) -> None:
    """Call ``fn`` whenever the chain changes (the options type keeps its docstring current)."""
    _listeners.append(fn)


def _changed() -> None:
    global _PARAMS
    _PARAMS = None
    for fn in _listeners:
        fn()


class Pipe:
    """The acting stages of a loop at some points of the chain, each with its state: one call per sample.

    ``ops`` is :data:`SCALAR` for one run (plain floats in, plain floats out) or :data:`ARRAY` for the
    runs of a batch. ``bool(pipe)`` tells whether any stage acts.
    """

    def __init__(self, loop, at: tuple[str, ...], ops, start: Start):
        acting = [s for s in stages(at) if s.acts(loop)]
        self._steps = [s.step for s in acting]
        self._states = [s.initial(loop, start) for s in acting]
        self._ops = ops

    def __bool__(self) -> bool:
        return bool(self._steps)

    def __call__(self, x, k: int):
        ops, states = self._ops, self._states
        for i, step in enumerate(self._steps):
            x, states[i] = step(ops, x, states[i], k)
        return x


def apply_sequence(loop, at: tuple[str, ...], x, T: float = 0.0) -> np.ndarray:
    """The stages of ``loop`` at the points ``at`` applied to a whole record ``x`` (one value per sample),
    the chain at rest at the record's first value: a stateless stage on the array at once, a stateful one
    sample by sample."""
    x = np.asarray(x, float)
    n = x.size
    for s in stages(at):
        if not s.acts(loop) or not n:
            continue
        state = s.initial(loop, Start(n, None, float(x[0]), T))
        if not s.stateful:
            x, _ = s.step(ARRAY, x, state, np.arange(n))
            continue
        out = np.empty(n)
        for k, v in enumerate(x.tolist()):
            out[k], state = s.step(SCALAR, v, state, k)
        x = out
    return x
