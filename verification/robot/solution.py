"""The result of a robot simulation: joint trajectories, recorded signals and solver statistics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["RobotSolution"]


@dataclass(frozen=True)
class RobotSolution:
    """Simulated closed loop. Arrays have one row per output time, one column per joint.

    Attributes
    ----------
    t : ndarray
        ``(N,)`` output times, s. Without ``output_dt`` the solver's steps; a time appears twice at a
        restart (left and right limits: ZOH updates, friction mode switches).
    q, qd : ndarray
        True joint positions and velocities, rad and rad/s.
    tau : ndarray
        Joint torque applied (after actuator, saturation and disturbance), N·m.
    u : ndarray
        Controller command (actuator input units; N·m when there is no actuator block).
    q_meas, qd_meas : ndarray
        Sensor outputs.
    ref, ref_qd : ndarray
        Desired position and velocity, rad and rad/s.
    friction : ndarray
        Coulomb friction torque acting (``M qdd = tau - bias - friction``), N·m.
    stuck : ndarray
        bool, joint stuck by friction.
    stats : dict
        solver (``"casadi.cvodes"``, ``"scipy.integrate.Radau"``), solver_choice, method_note,
        success, message, diverged, t_diverged, diverged_reason, n_events (friction mode switches),
        n_stick_intervals, n_segments, nfev, njev, nlu, wall_time_s; with CVODES also symbolic (what
        traced), integrator_calls, nsteps.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    q_meas: np.ndarray
    qd_meas: np.ndarray
    ref: np.ndarray
    ref_qd: np.ndarray
    friction: np.ndarray
    stuck: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def diverged(self) -> bool:
        """The run stopped at a divergence bound or a solver failure."""
        return bool(self.stats.get("diverged", False))

    @property
    def t_diverged(self) -> float | None:
        """Time of the divergence (s), or None."""
        return self.stats.get("t_diverged")

    def tracking_error(self, measured: bool = False) -> np.ndarray:
        """``q_d - q`` (rad), or ``q_d - q_meas`` with ``measured=True`` (the paper's plots)."""
        return self.ref - (self.q_meas if measured else self.q)

    def max_abs_error(self, t_from: float = 0.0, measured: bool = False) -> np.ndarray:
        """Per-joint max |tracking error| (rad) over ``t >= t_from``."""
        e = self.tracking_error(measured)[self.t >= t_from]
        return np.max(np.abs(e), axis=0) if e.size else np.full(self.q.shape[1], np.nan)

    def plot(self):
        """Positions with references, tracking errors and torques per joint; returns the Figure."""
        import matplotlib.pyplot as plt

        n = self.q.shape[1]
        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
        for i in range(n):
            (line,) = ax[0].plot(self.t, self.q[:, i], label=f"q{i + 1}")
            ax[0].plot(self.t, self.ref[:, i], "--", color=line.get_color(), label=f"q{i + 1} desired")
            ax[1].plot(self.t, self.tracking_error()[:, i], label=f"e{i + 1}")
            ax[2].plot(self.t, self.tau[:, i], label=f"tau{i + 1}")
        if self.diverged:
            for a in ax:
                a.axvline(self.t_diverged, color="r", lw=0.8)
        ax[0].set_ylabel("position (rad)")
        ax[1].set_ylabel("q_d - q (rad)")
        ax[2].set_ylabel("torque (N·m)")
        ax[2].set_xlabel("t (s)")
        for a in ax:
            a.legend(loc="best", fontsize="small")
            a.grid(True, alpha=0.3)
        fig.suptitle(f"{self.stats.get('solver', '')}: {self.stats.get('message', '')}", fontsize="small")
        fig.tight_layout()
        return fig
