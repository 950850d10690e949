"""Hybrid describing-function prediction of friction limit cycles in sampled-data joint servos.

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints",
section IV, eqs (12)-(16) and Table 1, with the corrections of ``shared/papers/README.md``:

* Coulomb friction in the forward path (eqs (13)-(16)). The element ``N`` takes the applied
  torque ``tau_a = M sin(wt)`` on an inertia with Coulomb friction ``F`` and returns the torque
  that actually accelerates it, ``tau_s`` (``tau_a - F sign(v)`` while sliding, 0 while stuck).
  With ``lam = F/M`` it does not depend on the inertia or on ``w``. The printed branch conditions
  are swapped: for ``lam < lam_star = 2/sqrt(pi^2 + 4) = 0.5370`` the inertia slides all the time
  and ``N = 1 - 2 lam^2 + 2j lam sqrt((2/pi)^2 - lam^2)`` (printed ``1 - lam^2``); above
  ``lam_star`` it sticks for part of each half period and the stick-slip formulas of eq (16) hold.
  :func:`coulomb_df_time_domain` checks both against a harmonic fit of the exact time response.
* The linear part ``L(jw)`` of eq (12) is derived here from the plant's state-space model for the
  loop cut at the friction element, not transcribed (eq (12) has stray factors of ``n`` and
  lacks the sampler's ``1/T``; eq (17) is unusable). See :func:`linear_part`.
* A limit cycle is predicted where ``1 + N(M) L(jw) = 0``; its stability follows Loeb's criterion.

Units: ``M`` is the amplitude of the applied torque at the friction element in N·m; the paper's
Table 1 prints it in "motor volts" ``M R / Kt`` (the stall voltage giving that torque), reported as
``M_volts``. ``M1`` is the amplitude of the fundamental of the measured output (``x1``,
potentiometer volts for the Kim joint).

Modules: :mod:`.elements` (the describing functions of single elements) and :mod:`.limit_cycles`
(the loop's linear part, the predicted limit cycles and their gain sensitivity).
"""

from servosynth.synthesis.describing_function.elements import (
    LAMBDA_STAR,
    backlash_df,
    coulomb_df,
    coulomb_df_time_domain,
    relay_df,
    saturation_df,
)
from servosynth.synthesis.describing_function.limit_cycles import (
    ROOT_TOLERANCE,
    LimitCycleAnalysis,
    LimitCyclePrediction,
    LimitCycleSensitivity,
    friction_element,
    limit_cycle_sensitivity,
    linear_part,
    predict_limit_cycles,
    refine_limit_cycle,
)

__all__ = [
    "LAMBDA_STAR",
    "ROOT_TOLERANCE",
    "LimitCycleAnalysis",
    "LimitCyclePrediction",
    "LimitCycleSensitivity",
    "backlash_df",
    "coulomb_df",
    "coulomb_df_time_domain",
    "friction_element",
    "limit_cycle_sensitivity",
    "linear_part",
    "predict_limit_cycles",
    "refine_limit_cycle",
    "relay_df",
    "saturation_df",
]
