"""The limits a plant-set design imposes on its gains: step, spectral radius, limit cycle, margins."""

from __future__ import annotations

import math
from dataclasses import dataclass

from servosynth.synthesis.spectral_radius import default_max_spectral_radius


@dataclass(frozen=True)
class DesignConstraints:
    """The limits the design NLP imposes at every plant of the set, each optional (``None``: none).

    A design reports its checks and binding constraints under the names the requirements have in
    a spec: ``overshoot``, ``settling_time``, ``max_sensitivity``, ``min_gain_margin_db``,
    ``min_phase_margin_deg``, and ``spectral_radius`` and ``predicted_limit_cycle_amplitude`` for the
    bounds ``max_spectral_radius`` and ``max_limit_cycle_amplitude``.

    Attributes
    ----------
    overshoot : float
        Largest overshoot of the linear sampled unit-step response, fraction of the step.
    settling_time : float
        Time after which every sample stays within ``settling_band`` of the final value, s.
    settling_band : float
        Half-width of the settling band, fraction of the step.
    max_spectral_radius : float
        Closed-loop spectral-radius bound; default ``exp(-4T/settling_time)`` (else 0.99).
    max_limit_cycle_amplitude : float
        Bound on the predicted limit-cycle amplitude ``M1`` at the output (output units, V for the
        Kim joint).
    limit_cycle_cut : str
        The friction element the describing function cuts the loop at; None: every friction element
        of the plant, each bounded (the worst one decides).
    horizon : float
        Length of the constrained step response, s; default ``6 * settling_time`` (30 s without).
    max_sensitivity : float
        Bound on the sensitivity peak ``Ms = max |1/(1 + L)|`` of the loop broken at the plant
        input (``L(z) = K S (zI - A0)^-1 Bu``).
    min_gain_margin_db, min_phase_margin_deg : float
        Margins at the plant input. They are enforced through the sensitivity-peak bound they
        imply, ``GM >= Ms/(Ms - 1)`` and ``PM >= 2 asin(1/(2 Ms))`` (sufficient, so conservative),
        and checked on the exact margins.
    """

    overshoot: float | None = None
    settling_time: float | None = None
    settling_band: float = 0.02
    max_spectral_radius: float | None = None
    max_limit_cycle_amplitude: float | None = None
    limit_cycle_cut: str | None = None
    horizon: float | None = None
    max_sensitivity: float | None = None
    min_gain_margin_db: float | None = None
    min_phase_margin_deg: float | None = None

    def _sensitivity_bounds(self) -> dict[str, float]:
        """The ``Ms`` bound of each requirement that implies one, by the requirement's name."""
        b = {}
        if self.max_sensitivity is not None:
            b["max_sensitivity"] = float(self.max_sensitivity)
        if self.min_gain_margin_db is not None:
            gm = 10 ** (self.min_gain_margin_db / 20)
            b["min_gain_margin_db"] = gm / (gm - 1) if gm > 1 else math.inf
        if self.min_phase_margin_deg is not None:
            b["min_phase_margin_deg"] = 1 / (2 * math.sin(math.radians(self.min_phase_margin_deg) / 2))
        return b

    def sensitivity_bound(self) -> float | None:
        """The tightest ``Ms`` bound asked for directly or implied by the margins (None: none)."""
        b = self._sensitivity_bounds()
        return min(b.values()) if b else None

    def spectral_radius_bound(self, T: float) -> tuple[float, str]:
        if self.max_spectral_radius is not None:
            return float(self.max_spectral_radius), "given"
        return default_max_spectral_radius(T, self.settling_time)

    def horizon_s(self) -> float:
        if self.horizon is not None:
            return float(self.horizon)
        return 6.0 * self.settling_time if self.settling_time else 30.0
