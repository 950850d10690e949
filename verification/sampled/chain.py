"""The signal chain around the digital controller: sensor, sampler, command path and amplifier."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class LoopOptions:
    """The signal chain around the digital controller: what a bench has between the sampler and the plant.

    Each sample ``k`` the chain runs in this order::

        y(kT) -> sensor_lag -> + sensor_noise -> ADC step -> controller -> u_command (what a bench logs)
              -> DAC step -> play (backlash) -> amplifier dead band -> saturation
              -> held (ZOH) from kT + computational_delay -> PWM bridge (pwm_coast)

    Parameters
    ----------
    computational_delay : float
        Delay from the sample to the new command, s, in ``[0, T)``.
    sensor_lag : float, optional
        Time constant of a first-order lag between ``y`` and the sampler, s.
    sensor_noise : float
        Standard deviation of white Gaussian noise on the sampled output, output units. It goes through
        the controller, as on a bench; seeded by ``noise_seed``.
    noise_seed : int
        Seed of the noise stream (the same seed gives the same run).
    adc_step : float, optional
        ADC step of the measured output, output units.
    dac_step : float, optional
        DAC step of the command, input units.
    backlash : float
        Width of a play between the command and the amplifier, input units (the output moves only when the
        input leaves the band ``out +- backlash/2``).
    dead_zone : float
        Half-width of the amplifier dead band, input units: ``|u| <= dead_zone`` gives 0, beyond it
        ``u - dead_zone sign(u)``.
    saturation : float, optional
        Amplifier limit ``|u| <= saturation``, input units.
    disturbance : float, Step, Ramp or callable
        Torque ``d(t)``, N·m, through the plant's ``E_disturbance``. A general callable needs the
        :class:`Stiff` solver (chosen automatically).
    friction : bool
        False simulates the plant without its friction elements.
    pwm_coast : float
        Fraction, in ``[0, 1]``, of each PWM off-time in which an H-bridge in coast (fast-decay) mode
        carries no current: the terminals then float at the back-EMF, so the mean armature voltage
        is ``D Vs + pwm_coast (1 - D) Ke v`` for duty ``D = min(|u| / pwm_supply, 1)`` instead of
        the command ``u = D Vs``. ``Ke v`` is the back-EMF of the state the input drives (``Ke =
        -A[j, j] / B[j]``: all damping of that state taken as electrical). 0: continuous current.
    pwm_supply : float, optional
        The bridge's supply ``Vs``, input units (needed when ``pwm_coast`` > 0). A command above it is
        full duty, ``D = 1``; the command itself is limited by ``saturation``, not here.
    """

    computational_delay: float = 0.0
    sensor_lag: float | None = None
    sensor_noise: float = 0.0
    noise_seed: int = 0
    adc_step: float | None = None
    dac_step: float | None = None
    backlash: float = 0.0
    dead_zone: float = 0.0
    saturation: float | None = None
    disturbance: object = 0.0
    friction: bool = True
    pwm_coast: float = 0.0
    pwm_supply: float | None = None

    def __post_init__(self):
        for name in ("computational_delay", "sensor_noise", "backlash", "dead_zone", "pwm_coast"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"LoopOptions.{name} must be finite and >= 0, got {v}")
        for name in ("sensor_lag", "adc_step", "dac_step", "saturation", "pwm_supply"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"LoopOptions.{name} must be None or finite and > 0, got {v}")
        if self.pwm_coast > 1:
            raise ValueError(f"LoopOptions.pwm_coast must be at most 1, got {self.pwm_coast}")
        if self.pwm_coast and self.pwm_supply is None:
            raise ValueError("LoopOptions.pwm_coast needs pwm_supply (the bridge's supply voltage)")

    def replace(self, **changes) -> LoopOptions:
        from dataclasses import replace

        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, values) -> LoopOptions:
        """Options from a mapping with these field names (other keys ignored; None means absent)."""
        kw = {}
        for f in fields(cls):
            v = values.get(f.name)
            if v is not None:
                kw[f.name] = v
        return cls(**kw)

    def as_mapping(self) -> dict:
        """The options that differ from the defaults (what a spec's ``verification`` section states)."""
        base = LoopOptions()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }

    @property
    def has_command_chain(self) -> bool:
        return bool(self.dac_step or self.backlash or self.dead_zone or self.saturation is not None)

    def command(self, u: float, play: float) -> tuple[float, float]:
        """Applied command and the new play state (the play output) for one controller command ``u``."""
        if self.dac_step:
            u = round(u / self.dac_step) * self.dac_step
        if self.backlash:
            h = 0.5 * self.backlash
            play = min(max(play, u - h), u + h)
            u = play
        if self.dead_zone:
            u = 0.0 if abs(u) <= self.dead_zone else u - math.copysign(self.dead_zone, u)
        if self.saturation is not None:
            u = min(max(u, -self.saturation), self.saturation)
        return u, play

    def command_batch(self, u: np.ndarray, play: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`command` for many runs at once (arrays of shape (R,))."""
        if self.dac_step:
            u = np.round(u / self.dac_step) * self.dac_step
        if self.backlash:
            h = 0.5 * self.backlash
            play = np.minimum(np.maximum(play, u - h), u + h)
            u = play
        if self.dead_zone:
            u = np.where(np.abs(u) <= self.dead_zone, 0.0, u - np.copysign(self.dead_zone, u))
        if self.saturation is not None:
            u = np.minimum(np.maximum(u, -self.saturation), self.saturation)
        return u, play

    def measure(self, y, noise):
        """Sampled measurement the controller sees: ``y`` plus ``noise`` (already scaled), ADC-rounded."""
        y = y + noise
        if self.adc_step:
            y = np.round(y / self.adc_step) * self.adc_step
        return y

    def noise(self, n_samples: int, runs: int | None = None) -> np.ndarray:
        """The noise sequence of a run (``runs``: one independent stream per run, seeds seed, seed+1, ...)."""
        if not self.sensor_noise:
            return np.zeros(n_samples if runs is None else (n_samples, runs))
        if runs is None:
            return self.sensor_noise * np.random.default_rng(self.noise_seed).standard_normal(n_samples)
        return self.sensor_noise * np.stack(
            [np.random.default_rng(self.noise_seed + r).standard_normal(n_samples) for r in range(runs)],
            axis=1,
        )
