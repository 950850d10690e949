"""Sampled-data simulation of single-joint servo loops: a continuous plant with sticking friction under a
digital controller, through the signal chain a bench has between its sampler and its plant.

One run is :func:`simulate`, many plants under one controller in lockstep :func:`simulate_batch`; both
return :class:`Solution`. :class:`LoopOptions` is the signal chain (sensor, sampler, command path,
amplifier, PWM bridge, disturbance); :class:`Exact` and :class:`Stiff` are the integration strategies.
"""

from servosynth.verification.sampled.batch import simulate_batch
from servosynth.verification.sampled.expm import expm_small
from servosynth.verification.sampled.options import LoopOptions
from servosynth.verification.sampled.pwm import PWM_DUTY_LEVELS, pwm_coast_state
from servosynth.verification.sampled.simulate import simulate
from servosynth.verification.sampled.solution import FrictionEvent, SimulationStats, Solution
from servosynth.verification.sampled.strategies import Exact, Stiff

__all__ = [
    "PWM_DUTY_LEVELS",
    "Exact",
    "FrictionEvent",
    "LoopOptions",
    "SimulationStats",
    "Solution",
    "Stiff",
    "expm_small",
    "pwm_coast_state",
    "simulate",
    "simulate_batch",
]
