"""What the robot simulation driver asks of an integration strategy, and what one piece returns.

A strategy (:class:`~servosynth.verification.robot.ScipyImplicit`,
:class:`~servosynth.verification.robot.Cvodes`) is immutable configuration; ``strategy.init(loop, ...)``
starts one run and returns an :class:`Integration` holding that run's state (step sizes, Jacobians,
compiled functions, the recorded points). The driver owns the hybrid logic (friction modes, ZOH
updates, payload switches) and calls the integration between restarts; it never asks which strategy
it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Integration", "Piece", "Strategy"]


@dataclass(frozen=True)
class Piece:
    """One piece of integration, from a restart to the end of the piece or its first event.

    Attributes
    ----------
    status : str
        ``"finished"`` (reached the end), ``"event"`` (stopped at an event) or ``"failed: <message>"``.
    t_end : float
        Where the piece stopped, s.
    y : ndarray
        State there (a fresh array the driver may change in place).
    fired : tuple of int
        Indices of the friction events (of the list handed in) that fired at ``t_end``.
    diverged : bool
        The divergence bound was reached at ``t_end``.
    counts : tuple of int
        ``(nfev, njev, nlu)`` of the piece.
    """

    status: str
    t_end: float
    y: np.ndarray
    fired: tuple[int, ...]
    diverged: bool
    counts: tuple[int, int, int]


class Integration(Protocol):
    """One run of a strategy: integrates pieces and records the output points."""

    strategy: Strategy

    def restart_times(self, t_final: float) -> list[float]:
        """Times in ``(0, t_final)`` where this integration must restart besides the driver's own."""

    def at_restart(self, t: float, y: np.ndarray) -> None:
        """The driver restarted at ``t`` (start, event or break time) with state ``y``."""

    def integrate_piece(
        self, t0: float, t1: float, y0: np.ndarray, events: list, *, after_mark: bool, command_jumped: bool
    ) -> Piece:
        """Integrate from ``(t0, y0)`` to ``t1`` or the first of ``events`` or the divergence bound.

        ``after_mark``: the previous piece ended at a break time, not at an event (the friction mode is
        the one it ran in); ``command_jumped``: the command (or reference) jumped at ``t0``.
        """

    def at_end(self, t: float, y: np.ndarray, stopped: bool) -> None:
        """The run ended at ``(t, y)``; ``stopped``: before ``t_final`` (failure, divergence, guard)."""

    def result(self) -> tuple[list, list, list, dict]:
        """Recorded times, states, the eight signal columns and strategy-specific statistics."""


class Strategy(Protocol):
    """An integration strategy: its name in ``stats["solver"]``, a note, and how to start a run."""

    name: str
    method_note: str

    def init(self, loop, *, rtol: float, atol: float, max_step: float, bounds: tuple, grid) -> Integration:
        """Start a run on ``loop`` (:class:`~servosynth.verification.robot.loop.ClosedLoop`).

        ``bounds`` is ``(q_bound, qd_bound, error_bound)``; ``grid`` the output times, or None for the
        strategy's own points.
        """
