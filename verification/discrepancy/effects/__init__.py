"""Library of candidate missing effects: one small module per effect, each a parametrised model change.

Every module defines ``NAME`` and ``candidates(ctx) -> list[Candidate]``: one candidate per place the
effect can act (each friction element, each inertia, ...), each with one parameter, its physical
bounds and what it sets: a plant parameter (placed by its role, from
the plant spec's ``parameters()``, never by the plant's name) or a
field of the loop (a field of a stage of :mod:`servosynth.verification.sampled.chain`). A module may
also say, in ``HINTS`` (``{other effect: experiment}``), which experiment separates it from a look-alike.
Adding an effect is one module in this package (:data:`MODULES` orders the bundled ones, the search's
tie order; a module it does not list follows them by name), or :func:`register` at run time.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass

import numpy as np

from servosynth.verification.discrepancy.model import Model

MODULES = (
    "coulomb_friction",
    "viscous_friction",
    "inertia_scale",
    "stiffness_scale",
    "input_gain_scale",
    "time_scale",
    "constant_disturbance",
    "sensor_lag",
    "delay",
    "dead_zone",
    "command_offset",
    "saturation",
    "backlash",
    "gear_backlash",
    "quantization",
    "pwm_coast",
)


@dataclass(frozen=True)
class Context:
    """What effects need to place themselves and bound their parameters.

    ``u_peak`` is the largest command magnitude of the run (input units, the logged command where
    there is one), ``v_peak[i]`` the largest |x_i| of the nominal replay, ``T`` the sample time
    (s); ``replay`` is ``"plant"`` (the plant alone from the logged command) or ``"closed"``;
    ``delay_measured`` tells that the command log already gave the delay.
    """

    model: Model
    T: float
    u_peak: float
    v_peak: np.ndarray
    replay: str = "plant"
    delay_measured: bool = False


@dataclass(frozen=True)
class Candidate:
    """One parametrised change of the model.

    The value (``parameter``, in ``unit``) sets the plant parameter ``plant_key`` to ``factor *
    value``, or the loop field ``loop_key`` to the value (None at ``none_at``: the field's absent
    value). ``nominal`` leaves the model unchanged; ``bounds`` are physical limits. ``scale`` is how
    the search spaces its grid over the bounds: ``"linear"``, ``"log"`` (bounds > 0), ``"log0"``
    (from 0, geometric towards the upper bound: small values resolved) or ``"symlog"`` (the same
    both ways from 0). ``convex`` False asks for a denser multi-start grid. ``preference`` orders
    look-alikes: when candidates explain the record equally well the lowest is named (the more
    common physical cause) and the others are reported as ambiguous.
    """

    effect: str
    parameter: str
    unit: str
    bounds: tuple[float, float]
    nominal: float
    where: str = ""
    plant_key: str | None = None
    loop_key: str | None = None
    factor: float = 1.0
    none_at: float | None = None
    scale: str = "linear"
    convex: bool = True
    preference: int = 5

    @property
    def log(self) -> bool:
        return self.scale == "log"

    @property
    def key(self) -> str:
        return f"{self.effect}[{self.where}]" if self.where else self.effect

    def apply(self, model: Model, value: float) -> Model:
        return apply_all(model, {self: value})


def apply_all(nominal: Model, values: dict[Candidate, float]) -> Model:
    """``nominal`` with every candidate set to its value (plant parameters in one validated change)."""
    plant_vals, loop_vals = {}, {}
    for c, v in values.items():
        v = float(v)
        if c.plant_key is not None:
            plant_vals[c.plant_key] = c.factor * v
        else:
            absent = c.none_at is not None and abs(v - c.none_at) <= 1e-9 * max(abs(c.none_at), 1e-300)
            loop_vals[c.loop_key] = None if absent else v
    plant = nominal.plant.with_parameters(**plant_vals) if plant_vals else nominal.plant
    return Model(plant, {**nominal.loop, **loop_vals})


_REGISTERED: dict[str, object] = {}


def register(effect) -> None:
    """Add an effect defined at run time: any object with ``NAME`` and ``candidates(ctx)`` (a module or a
    namespace), searched after the bundled ones."""
    if not (isinstance(getattr(effect, "NAME", None), str) and callable(getattr(effect, "candidates", None))):
        raise TypeError("an effect has NAME (str) and candidates(ctx)")
    if effect.NAME in modules():
        raise ValueError(f"effect {effect.NAME!r} exists")
    _REGISTERED[effect.NAME] = effect


def unregister(name: str) -> None:
    """Remove an effect :func:`register` added."""
    del _REGISTERED[name]


def modules() -> dict:
    """Every effect by name, in search order: :data:`MODULES`, the package's other modules by name, then
    the registered ones."""
    out = {m: importlib.import_module(f"{__name__}.{m}") for m in MODULES}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name not in out and not info.name.startswith("_"):
            out[info.name] = importlib.import_module(f"{__name__}.{info.name}")
    return {**out, **_REGISTERED}


def all_candidates(ctx: Context, names=None) -> list[Candidate]:
    out = []
    for name, mod in modules().items():
        if names is None or name in names:
            out.extend(mod.candidates(ctx))
    return out


def holding_torque(plant, velocity_index: int, column: np.ndarray, u: float) -> float:
    """Torque (N·m) a held command ``u`` produces at rest against a torque entering by ``column`` and
    holding velocity ``velocity_index`` still: ``A x + B u + column lam = 0``, ``x[v] = 0``."""
    A, B = plant.A, plant.B[:, 0]
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n], M[n, velocity_index] = A, column, 1.0
    sol = np.linalg.lstsq(M, np.concatenate([-B * u, [0.0]]), rcond=None)[0]
    return float(abs(sol[n]))


def loop_value(model: Model, key: str, default: float = 0.0) -> float:
    v = model.loop.get(key)
    return default if v is None else float(v)
