"""The scipy strategy: Radau IIA or BDF on the Python right-hand side, events located as solve_ivp does."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.integrate import BDF, Radau
from scipy.optimize import brentq

from servosynth.verification.robot.strategy import Piece

__all__ = ["ScipyImplicit"]

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class ScipyImplicit:
    """scipy's implicit stiff stepper, ``"Radau"`` (Radau IIA, order 5) or ``"BDF"``, on the Python
    right-hand side with a finite-difference Jacobian; events by sign change and ``brentq`` on the dense
    output. Works for any plant, controller and reference; the tight-tolerance reference in the tests.

    Parameters
    ----------
    method : {"Radau", "BDF"}
        The stepper. Radau restarts better (BDF drops to order 1 at every restart).
    """

    method: str = "Radau"

    method_note: ClassVar[str] = (
        "implicit stiff stepper (scipy Radau/BDF) driven piecewise between ZOH updates and friction "
        "events (sign change + brentq on dense output); finite-difference Jacobian reused across restarts"
    )

    def __post_init__(self):
        if self.method not in ("Radau", "BDF"):
            raise ValueError("method must be an implicit stiff method: 'Radau' or 'BDF'")

    @property
    def name(self) -> str:
        """``stats["solver"]``: ``"scipy.integrate.<method>"``."""
        return f"scipy.integrate.{self.method}"

    def init(self, loop, *, rtol, atol, max_step, bounds, grid) -> _ScipyIntegration:
        """Start a run on ``loop``; see :class:`~servosynth.verification.robot.strategy.Strategy`."""
        return _ScipyIntegration(self, loop, rtol, atol, max_step, bounds, grid)


class _ScipyIntegration:
    """One run: the stepper's step size and Jacobian carried across restarts, the recorded points."""

    def __init__(self, strategy: ScipyImplicit, loop, rtol, atol, max_step, bounds, grid):
        self.strategy = strategy
        self.loop = loop
        self.stepper = {"Radau": Radau, "BDF": BDF}[strategy.method]
        self.rtol, self.atol, self.max_step = rtol, atol, max_step
        self.grid, self.grid_pos = grid, 0
        self.divergence = _divergence_event(loop, *bounds)
        eig_act = np.abs(np.linalg.eigvals(loop.act.A)) if loop.act.n_states else np.zeros(1)
        self.t_fast = 1.0 / np.max(eig_act) if np.max(eig_act) > 0 else np.inf
        self.first_step = None
        self.J = None
        self.rec_t, self.rec_y, self.rec_sig = [], [], []

    def restart_times(self, t_final: float) -> list[float]:
        return []  # the divergence event reads the reference numerically: kinks inside a piece are fine

    def _record(self, ts, ys) -> None:
        for tt, yy in zip(ts, ys.T, strict=True):
            self.rec_t.append(float(tt))
            self.rec_y.append(yy.copy())
            self.rec_sig.append(self.loop.signals(tt, yy))

    def _on_step(self, t_old, t_new, y_new, get_dense) -> None:
        if self.grid is None:
            self._record([t_new], y_new[:, None])
            return
        grid, lo = self.grid, self.grid_pos
        hi = int(np.searchsorted(grid, t_new, side="left"))
        if hi > lo:
            self._record(grid[lo:hi], get_dense()(grid[lo:hi]))
            self.grid_pos = hi

    def at_restart(self, t, y) -> None:
        if self.grid is None:
            self._record([t], y[:, None])

    def integrate_piece(self, t0, t1, y0, events, *, after_mark, command_jumped) -> Piece:
        h0 = None if self.first_step is None else min(self.first_step, t1 - t0)
        if command_jumped and h0 is not None:
            # a command jump excites the actuator's fast modes: start at its time constant
            # instead of paying for rejected steps (about 25% fewer evaluations, same answer)
            h0 = min(h0, self.t_fast)
        funcs = [(e, e.direction) for e in events] + [(self.divergence, -1)]
        status, t_end, y, fired, self.first_step, self.J, counts = _integrate_piece(
            self.loop,
            self.stepper,
            t0,
            t1,
            y0,
            funcs,
            rtol=self.rtol,
            atol=self.atol,
            h0=h0,
            max_step=self.max_step,
            J0=self.J if after_mark else None,  # the Jacobian of the same mode
            on_step=self._on_step,
        )
        m = len(events)
        return Piece(status, t_end, y, tuple(i for i in fired if i < m), m in fired, counts)

    def at_end(self, t, y, stopped) -> None:
        grid = self.grid
        if grid is not None and (
            self.grid_pos < len(grid) and grid[self.grid_pos] <= t * (1 + 1e-12) or stopped
        ):
            self._record([t], y[:, None])  # t_final itself, or the point where the run stopped

    def result(self):
        sig = list(zip(*self.rec_sig, strict=True)) if self.rec_sig else [[]] * 8
        return self.rec_t, self.rec_y, sig, {}


def _crossed(g_old: float, g_new: float, direction: int) -> bool:
    """solve_ivp's rule: a sign change (or a touch of zero) in the event's direction."""
    up = g_old <= 0 <= g_new
    down = g_old >= 0 >= g_new
    return up if direction > 0 else down if direction < 0 else up or down


def _integrate_piece(loop, method_cls, t0, t1, y0, events, *, rtol, atol, h0, max_step, J0, on_step):
    """Integrate ``loop.rhs`` on ``[t0, t1]`` until ``t1`` or the first terminal event.

    Drives scipy's ``Radau``/``BDF`` stepper directly (rather than ``solve_ivp``) so that a restart
    after a ZOH update keeps the step size and the Jacobian of the previous piece. Events are located
    as ``solve_ivp`` does: sign change over an accepted step, then ``brentq`` on the step's dense
    output. ``on_step(t_old, t_new, y_new, get_dense)`` records output.

    Returns ``(status, t_end, y_end, fired, h_next, J, counts)``; status is ``"finished"``, ``"event"``
    or ``"failed: <message>"``.
    """
    state = {"J0": J0, "nfd": 0}

    def jac(t, y):
        if state["J0"] is not None:  # reuse the previous piece's Jacobian for the first Newton solve
            J, state["J0"] = state["J0"], None
            return J
        f0 = loop.rhs(t, y)
        h = np.sqrt(_EPS) * np.maximum(np.abs(y), 1.0)
        J = np.empty((y.size, y.size))
        for j in range(y.size):
            yj = y.copy()
            yj[j] += h[j]
            J[:, j] = (loop.rhs(t, yj) - f0) / h[j]
        state["nfd"] += y.size + 1
        return J

    solver = method_cls(loop.rhs, t0, y0, t1, rtol=rtol, atol=atol, first_step=h0, max_step=max_step, jac=jac)
    g_old = [ev(t0, y0) for ev, _ in events]
    status, fired, t_end, y_end = "finished", [], t1, None
    h_next = h0
    while solver.status == "running":
        t_old, h_before = solver.t, solver.h_abs
        msg = solver.step()
        if solver.status == "failed":
            status, t_end, y_end = f"failed: {msg}", solver.t, solver.y.copy()
            break
        t_new, y_new = solver.t, solver.y
        g_new = [ev(t_new, y_new) for ev, _ in events]
        active = [i for i, (ev, d) in enumerate(events) if _crossed(g_old[i], g_new[i], d)]
        dense = None
        if active:
            dense = solver.dense_output()
            roots = {}
            for i in active:
                ev = events[i][0]
                roots[i] = brentq(
                    lambda s, ev=ev, d=dense: ev(s, d(s)), t_old, t_new, xtol=4 * _EPS, rtol=4 * _EPS
                )
            t_ev = min(roots.values())
            fired = [i for i, r in roots.items() if r <= t_ev + 4 * _EPS * max(1.0, abs(t_ev))]
            status, t_end, y_end = "event", t_ev, dense(t_ev)
            on_step(t_old, t_ev, y_end, lambda d=dense: d)
            h_next = max(h_before, t_ev - t_old)
            break
        on_step(t_old, t_new, y_new, solver.dense_output)
        g_old = g_new
        # a step clipped to t1 says nothing about the next step size; keep the one before it
        h_next = h_before if solver.status == "finished" else solver.h_abs
        y_end = y_new.copy()
    if y_end is None:
        y_end = solver.y.copy()
        t_end = solver.t
    counts = (solver.nfev + state["nfd"], solver.njev, solver.nlu)
    return status, float(t_end), y_end, fired, h_next, getattr(solver, "J", None), counts


def _divergence_event(loop, q_bound, qd_bound, error_bound):
    """The divergence bound as an event function (falls to zero at the first bound reached)."""
    n = loop.n

    def div(t, y):
        g_qd = (qd_bound - np.max(np.abs(y[n : 2 * n]))) * q_bound / qd_bound
        g = min(q_bound - np.max(np.abs(y[:n])), g_qd)
        if error_bound is not None:
            e = np.max(np.abs(loop.ref_at(t)[0] - y[:n]))
            g = min(g, (error_bound - e) * q_bound / error_bound)
        return g

    return div
