"""The model a diagnosis replays (plant spec + loop chain) and its two replays: the plant alone from the
logged command, and the whole loop from the reference.

A :class:`Model` is what an effect can change: ``plant`` is the spec's plant object (anything with
``build()`` and ``parameters()`` / ``with_parameters()``, the ParametricPlant interface of
servosynth.plants.parameters) and ``loop`` the fields of
:class:`~servosynth.verification.sampled.LoopOptions`, the signal chain's
(:mod:`servosynth.verification.sampled.chain`). A bench logs its command after the DAC: the plant
replay applies the chain's ``amplifier`` stages (after that point, e.g. offset, play, dead band,
saturation) to the logged command, the closed replay runs the whole chain.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from servosynth.plants.linear import LinearPlant, rest_state
from servosynth.verification.references import Tabulated
from servosynth.verification.sampled import LoopOptions, chain, simulate


class _SpecLoopKeys(Sequence):
    """The loop fields a spec's ``verification`` section states, as the chain has them (stages registered
    at run time included)."""

    @staticmethod
    def _names() -> tuple[str, ...]:
        return tuple(p.name for p in chain.params() if p.in_spec)

    def __getitem__(self, i):
        return self._names()[i]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, key) -> bool:
        return key in self._names()


LOOP_KEYS = _SpecLoopKeys()
"""The loop fields a spec can state (a loop field outside it, e.g. ``command_offset``, a diagnosis can fit
but an updated spec cannot hold)."""


@dataclass(frozen=True, eq=False)
class Model:
    """Plant spec and loop options (never mutated; :meth:`changed` returns a new model)."""

    plant: object
    loop: dict = field(default_factory=dict)

    def changed(self, plant=None, **loop) -> Model:
        return Model(self.plant if plant is None else plant, {**self.loop, **loop})

    def build(self) -> LinearPlant:
        """The LinearPlant (cached on the model; friction elements of level 0 dropped)."""
        p = self.__dict__.get("_plant")
        if p is None:
            p = self.plant.build()
            keep = tuple(e for e in p.friction if e.level > 0)
            if len(keep) != len(p.friction):
                from dataclasses import replace

                p = replace(p, friction=keep)
            object.__setattr__(self, "_plant", p)
        return p

    def options(self, **over) -> LoopOptions:
        """The simulator's options of this model's loop (keys that are no chain field are left out)."""
        names = {p.name for p in chain.params()}
        return LoopOptions.from_mapping({k: v for k, v in {**self.loop, **over}.items() if k in names})


def amplifier(loop: dict, u: np.ndarray, T: float) -> np.ndarray:
    """The chain after the log point (its ``amplifier`` stages) applied to a held command sequence (one
    value per sample of ``T`` s), at rest at the first command."""
    return chain.apply_sequence(Model(None, loop).options(), ("amplifier",), u, T)


def lag(t: np.ndarray, y: np.ndarray, tau: float) -> np.ndarray:
    """Exact first-order lag of the piecewise-linear signal ``y(t)`` starting at rest at ``y[0]``."""
    out = np.empty_like(y)
    out[0] = y[0]
    h = np.diff(t)
    a = np.exp(-h / tau)
    c = 1 - tau / h * (1 - a)
    dy = np.diff(y)
    for k in range(1, y.size):
        out[k] = a[k - 1] * out[k - 1] + (1 - a[k - 1]) * y[k - 1] + dy[k - 1] * c[k - 1]
    return out


@dataclass(frozen=True)
class _Held:
    """Open-loop playback: the applied command of sample k."""

    T: float
    u: tuple

    def initial_state(self, y0):
        return 0

    def step(self, k, y, r):
        return self.u[min(k, len(self.u) - 1)], k + 1


_ZERO_REF = Tabulated((0.0, 1.0), (0.0, 0.0))


@dataclass(frozen=True)
class Replay:
    """A replay's output ``y`` at the comparison instants, the applied command per sample, and the state
    at the sample instants; ``ok`` False when it diverged or the simulator refused."""

    y: np.ndarray
    u: np.ndarray
    x: np.ndarray
    ok: bool
    message: str = ""


def plant_replay(model: Model, held: np.ndarray, T: float, t_cmp: np.ndarray, y0: float, n_out: int = 4):
    """The plant alone driven by the logged command ``held`` (one value per sample, before the
    amplifier), output at ``t_cmp`` (s from the record start; the sensor filter included)."""
    K = held.size - 1
    applied = amplifier(model.loop, held, T)
    plant = model.build()
    d = float(model.loop.get("disturbance") or 0.0)
    # the measurement chain is not replayed (the sensor lag is applied to the output below), the
    # command chain is already in ``applied``
    opts = model.options().without("sensor", *chain.ALGEBRAIC)
    tau = model.loop.get("sensor_lag")
    # a record sampled at the sample instants needs no intersample output (nor its exponentials)
    on_grid = not tau and np.allclose(t_cmp / T, np.round(t_cmp / T), rtol=0.0, atol=1e-9)
    try:
        x0 = rest_state(plant, y0, float(applied[0]), d)
        with np.errstate(all="ignore"):
            sol = simulate(
                plant,
                _Held(T, tuple(applied.tolist())),
                _ZERO_REF,
                K * T,
                loop=opts,
                x0=x0,
                output_dt=None if on_grid else T / n_out,
            )
    except (RuntimeError, ValueError, np.linalg.LinAlgError, OverflowError) as exc:
        return Replay(np.full(t_cmp.size, np.nan), applied, np.full((K + 1, 0), np.nan), False, str(exc))
    y, xs = sol.y, (sol.x if on_grid else sol.x[::n_out])
    if tau:
        y = lag(sol.t, y, float(tau))
    if not np.all(np.isfinite(y)):
        return Replay(np.full(t_cmp.size, np.nan), applied, xs, False, "diverges")
    if on_grid:
        return Replay(y[np.round(t_cmp / T).astype(int)], applied, xs, True)
    return Replay(CubicSpline(sol.t, y)(np.clip(t_cmp, 0.0, sol.t[-1])), applied, xs, True)


def closed_replay(model: Model, controller, reference, t_final: float, y0: float, *, seed: int | None = None):
    """The whole loop from the reference (the controller in it, with the spec's measurement chain and
    sensor noise of stream ``seed``); returns the Solution, or None when it fails."""
    plant = model.build()
    over = {} if seed is None else {"noise_seed": seed}
    d = float(model.loop.get("disturbance") or 0.0)
    try:
        with np.errstate(all="ignore"):
            sol = simulate(
                plant,
                controller,
                reference,
                t_final,
                loop=model.options(**over),
                x0=rest_state(plant, y0, 0.0, d),
            )
    except (RuntimeError, ValueError, np.linalg.LinAlgError, OverflowError):
        return None
    return sol if np.all(np.isfinite(sol.y_measured)) else None
