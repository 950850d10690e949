"""Figures of the linear sampled loop the design's limits are checked on: step overshoot and settling
time, and the margins of the loop broken at the plant input."""

from __future__ import annotations

import math
import warnings

import numpy as np

from servosynth.synthesis.delayed_output import AugmentedLoop


def input_loop_frequency_response(loop: AugmentedLoop, T: float, omega: np.ndarray) -> np.ndarray:
    """``g(w)``, shape ``(len(w), p)``: the loop broken at the plant input is ``L = g(w) @ K``
    (``L(z) = K S (zI - A0)^-1 Bu``, linear in the gains)."""
    N = loop.A0.shape[0]
    z = np.exp(1j * np.asarray(omega, float) * T)
    X = np.linalg.solve(
        z[:, None, None] * np.eye(N) - loop.A0, np.broadcast_to(loop.Bu, (z.size, N))[..., None]
    )
    return (loop.S @ X)[..., 0]


def input_loop_margins(loop: AugmentedLoop, K, T: float) -> dict:
    """Gain margin (dB), phase margin (deg), their frequencies and the sensitivity peak of the loop
    broken at the plant input (``control.stability_margins`` of ``K S (zI - A0)^-1 Bu``)."""
    import control

    K = np.asarray(K, float)
    sys = control.ss(loop.A0, loop.Bu.reshape(-1, 1), (K @ loop.S).reshape(1, -1), 0, T)
    with warnings.catch_warnings():  # its fallback to the frequency-response method is the accurate one
        warnings.filterwarnings("ignore", message="stability_margins: Falling back", category=UserWarning)
        gm, pm, sm, wpc, wgc, _ = control.stability_margins(sys)
    return {
        "gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else math.inf,
        "phase_margin_deg": float(pm) if np.isfinite(pm) else math.inf,
        "phase_crossover_rad_s": float(wpc),
        "gain_crossover_rad_s": float(wgc),
        "sensitivity_peak": float(1.0 / sm) if sm > 0 else math.inf,
    }


def step_figures(y: np.ndarray, T: float, band: float) -> tuple[float, float]:
    """Overshoot (fraction) and settling time (s) of unit-step samples ``y[k] = y(kT)`` from 0,
    as ``servosynth.verification.checks.step_metrics`` measures them (band exit interpolated)."""
    overshoot = max(0.0, float(np.max(y)) - 1.0)
    out = np.flatnonzero(np.abs(y - 1.0) > band)
    if out.size == 0:
        return overshoot, 0.0
    i = int(out[-1])
    if i == y.size - 1:
        return overshoot, math.inf
    lvl = 1.0 + band if y[i] > 1.0 else 1.0 - band
    return overshoot, float((i + (lvl - y[i]) / (y[i + 1] - y[i])) * T)
