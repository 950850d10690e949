"""Integration strategies of the sampled-data simulator: :class:`Exact` and :class:`Stiff`."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Exact:
    """Piecewise matrix-exponential integration (exact for piecewise-affine inputs).

    Parameters
    ----------
    max_substep : float, optional
        Longest event-detection substep, s. Default ``0.5 / rho`` with ``rho`` the spectral radius
        of the plant matrix (and ``1/sensor_lag``), and at most a quarter sample. Sign changes and
        tangential dips of the event functions are detected on this grid, then located exactly.
    """

    max_substep: float | None = None

    @property
    def name(self) -> str:
        return "exact"


@dataclass(frozen=True)
class Stiff:
    """scipy ``solve_ivp`` with terminal events between samples (any disturbance function)."""

    rtol: float = 1e-8
    atol: float = 1e-10
    method: str = "Radau"

    @property
    def name(self) -> str:
        return f"stiff ({self.method}, rtol={self.rtol:g}, atol={self.atol:g})"
