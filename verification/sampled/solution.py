"""What a sampled-data simulation returns: the :class:`Solution` of one run, its friction events and stats."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EVENT_KINDS = ("stick", "breakaway", "reversal")
"""The kinds of :class:`FrictionEvent`, in the order the batch code numbers them."""


@dataclass(frozen=True)
class FrictionEvent:
    """A friction mode change: ``kind`` is ``"stick"``, ``"breakaway"`` or ``"reversal"``."""

    t: float
    element: str
    kind: str


@dataclass(frozen=True)
class SimulationStats:
    """How the run was computed (solver honesty) and how long it took.

    ``n_friction_events``: mode changes (stick, breakaway, reversal; simultaneous changes count
    once). ``n_stick_intervals``: times an element entered the stuck state, including at t = 0.
    ``n_contact_events``: gear-backlash switches (teeth leaving or making contact).
    ``n_matrix_exponentials``: exponentials computed in this call (cached per mode and interval
    length, and kept across calls on the same unchanged plant object, so a repeat run counts 0).
    """

    solver: str
    n_samples: int
    n_friction_events: int
    n_stick_intervals: int
    n_matrix_exponentials: int
    substeps_per_interval: int
    wall_time_s: float
    n_contact_events: int = 0


@dataclass(frozen=True)
class Solution:
    """Result of :func:`simulate`.

    ``t`` is the sample grid ``kT`` (or the ``output_dt`` grid); ``x`` (len(t), n) plant states,
    ``y = C x`` true output, ``u`` applied (saturated, quantised, delayed) command held at ``t``,
    ``r`` the reference at ``t``. ``u_command`` and ``y_measured`` are the controller's raw output
    and its input at ``sample_times``. ``stuck[:, i]`` tells whether friction element ``i`` is stuck.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    sample_times: np.ndarray
    stats: SimulationStats
    u_command: np.ndarray
    y_measured: np.ndarray
    stuck: np.ndarray
    events: tuple[FrictionEvent, ...] = ()
    friction_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ()
    T: float = 0.0
    computational_delay: float = 0.0

    def plot(self):
        import matplotlib.pyplot as plt

        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
        ax1.plot(self.t, self.r, "k--", lw=1, label="r")
        ax1.plot(self.t, self.y, lw=1.2, label="y")
        for i, name in enumerate(self.friction_names):
            s = self.stuck[:, i]
            if s.any():
                ax1.fill_between(
                    self.t,
                    0,
                    1,
                    where=s,
                    transform=ax1.get_xaxis_transform(),
                    alpha=0.12,
                    step="post",
                    label=f"{name} stuck",
                )
        ax1.set_ylabel("output")
        ax1.legend(loc="best", fontsize=8)
        ax2.step(self.t, self.u, where="post", lw=1)
        ax2.set_ylabel("u (applied)")
        ax2.set_xlabel("t (s)")
        ax1.set_title(f"{self.stats.solver}: {self.stats.n_friction_events} friction events")
        fig.tight_layout()
        return fig
