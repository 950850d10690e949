"""The CVODES strategy: CasADi's CVODES on the loop built symbolically, events by scan and re-integration.

CasADi is imported only when a run builds its first loop (:mod:`.cvodes_loop`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from servosynth.verification.robot.cvodes_loop import CasadiLoop
from servosynth.verification.robot.strategy import Piece

__all__ = ["Cvodes", "CvodesIntegration"]


@dataclass(frozen=True)
class Cvodes:
    """CasADi's CVODES (SUNDIALS variable-order BDF) on the loop built symbolically, exact Jacobian by AD.

    The robot's ``mass_matrix``/``bias_torque``, a continuous controller's ``output``/``derivative``,
    the reference and the disturbance are traced with CasADi symbols (plain numpy arithmetic traces;
    each trace is checked against the numeric function). What does not trace runs as a numeric CasADi
    callback with finite-difference derivatives (``stats["symbolic"]`` says which). Integration restarts
    at every ZOH instant, reference kink and friction mode change; inside a piece the event functions
    are scanned every ``scan_dt`` s (and between scan points by the curvature of three), and a crossing
    is located by re-integrating the bracketing scan interval on 16 points, down to ``event_tol`` s.
    ``max_step`` of :func:`~servosynth.verification.robot.simulate_robot` does not apply (CVODES sizes
    its own steps). CVODES gets ``tolerance_factor`` times the tolerances asked for: its local error
    test is looser than Radau IIA's, and 1e-3 gives errors like Radau's at the same nominal rtol (BDF's
    cost grows slowly with accuracy). BDF is weak on lightly damped oscillations (an unstable loop
    ringing): there it costs about what Radau does.

    Parameters
    ----------
    scan_dt : float
        Spacing of the event scan inside a piece, s.
    event_tol : float
        Width to which a crossing is located, s (relative above 1 s).
    max_num_steps : int
        CVODES's step limit per call.
    tolerance_factor : float
        Multiplies ``rtol`` and ``atol`` before they reach CVODES.
    """

    scan_dt: float = 5e-4
    event_tol: float = 1e-12
    max_num_steps: int = 50_000
    tolerance_factor: float = 1e-3

    name: ClassVar[str] = "casadi.cvodes"
    method_note: ClassVar[str] = (
        "CVODES (CasADi) on the symbolic loop, exact Jacobian; restarts at ZOH updates, reference kinks "
        "and friction events (scan every scan_dt, crossing located by re-integration to event_tol)"
    )

    def init(self, loop, *, rtol, atol, max_step, bounds, grid) -> CvodesIntegration:
        """Start a run on ``loop``; see :class:`~servosynth.verification.robot.strategy.Strategy`."""
        return CvodesIntegration(self, loop, rtol, atol, bounds, grid)


class CvodesIntegration:
    """One run: a :class:`CasadiLoop` per robot of the schedule (built on first use), the recorded points
    with their piece parameters; the signals are computed at the end, in one batch per robot."""

    def __init__(self, strategy: Cvodes, loop, rtol, atol, bounds, grid):
        self.strategy = strategy
        self.loop = loop
        self.rtol, self.atol, self.bounds, self.grid = rtol, atol, bounds, grid
        # the pieces read the reference: a continuous controller, or the error bound
        self.need_ref = not loop.sampled or bounds[2] is not None
        self.loops: dict[int, CasadiLoop] = {}
        self.rec_t, self.rec_y, self.rec_p = [], [], []

    def casadi_loop(self, y: np.ndarray) -> CasadiLoop:
        """The symbolic loop of the current robot (built with ``y`` as the probe state if new)."""
        r = self.loop.robot
        cl = self.loops.get(id(r))
        if cl is None:
            cl = self.loops[id(r)] = CasadiLoop(
                self.loop,
                r,
                self.strategy,
                self.rtol,
                self.atol,
                self.bounds,
                self.need_ref,
                y,
                0.0,
            )
        return cl

    def untraced(self, y: np.ndarray) -> list[str]:
        """Parts of the current loop (robot, controller, reference, disturbance) that did not trace."""
        return [k for k, v in self.casadi_loop(y).notes.items() if v != "traced"]

    def restart_times(self, t_final: float) -> list[float]:
        if not self.need_ref:
            return []
        # the reference's piece constants hold for one piece: restart at its kinks
        return [float(b) for b in getattr(self.loop.ref, "breakpoints", ()) if 0 < b < t_final]

    def _record(self, t: float, y: np.ndarray, p: np.ndarray | None = None) -> None:
        self.rec_t.append(float(t))
        self.rec_y.append(y.copy())
        cl = self.casadi_loop(y)
        self.rec_p.append((cl, cl.params(float(t), 1e-9) if p is None else p))

    def _on_point(self, t, y, p, t_out) -> None:
        # scan points without an output grid, else the grid points
        if self.grid is None:
            self._record(t, y, p)
        elif t_out is not None:
            self._record(t_out, y, p)

    def at_restart(self, t, y) -> None:
        if self.grid is None:
            self._record(t, y)

    def integrate_piece(self, t0, t1, y0, events, *, after_mark, command_jumped) -> Piece:
        status, t_end, y, fired, counts = _integrate_piece_cvodes(
            self.casadi_loop(y0), t0, t1, y0, events, self._on_point, self.grid
        )
        m = len(events)
        return Piece(status, t_end, y, tuple(i for i in fired if i < m), m in fired, counts)

    def at_end(self, t, y, stopped) -> None:
        grid = self.grid
        if grid is not None and (stopped or np.any(np.abs(grid - t) <= 1e-12 * max(1.0, t))):
            self._record(t, y)  # t_final itself, or the point where the run stopped

    def result(self):
        n = self.loop.n
        if self.rec_t:
            sig = [np.empty((len(self.rec_t), n)) for _ in range(8)]
            rt, ry = np.array(self.rec_t), np.array(self.rec_y)
            for cl in self.loops.values():
                idx = np.array([i for i, (c, _) in enumerate(self.rec_p) if c is cl], int)
                if idx.size:
                    P = np.array([self.rec_p[i][1] for i in idx]).T
                    for k, v in enumerate(cl.signals(rt[idx], ry[idx].T, P)):
                        sig[k][idx] = v.T
            sig[7] = sig[7].astype(bool)
        else:
            sig = [[]] * 8
        loops = self.loops.values()
        extra = {
            "symbolic": {part: how for cl in loops for part, how in cl.notes.items()},
            "integrator_calls": sum(cl.counts["calls"] for cl in loops),
            "nsteps": sum(cl.counts["nsteps"] for cl in loops),
        }
        return self.rec_t, self.rec_y, sig, extra


def _indicator_rows(loop, evs) -> list[int]:
    """Row of :attr:`CasadiLoop.indicators` for each Python event of ``loop.events()``, then divergence."""
    n = loop.n
    rows = []
    for e in evs:
        j = e.joint
        rows.append(j if e.kind == "zero_velocity" else (n + j if e.sign > 0 else 2 * n + j))
    return rows + [3 * n]


def _first_crossing(Z: np.ndarray) -> int | None:
    """Index k >= 1 of the first grid interval (k-1, k] in which a row falls to or below zero (from >= 0),
    or in which three positive values bend below zero (a parabola through them); None."""
    down = (Z[:, :-1] >= 0) & (Z[:, 1:] <= 0)
    k_cross = int(np.argmax(down.any(axis=0))) + 1 if down.any() else None
    if Z.shape[1] >= 3:
        g0, g1, g2 = Z[:, :-2], Z[:, 1:-1], Z[:, 2:]
        curv = g0 - 2 * g1 + g2
        with np.errstate(divide="ignore", invalid="ignore"):
            vmin = g1 - (g2 - g0) ** 2 / (8 * curv)
            vert = (g0 - g2) / (2 * curv)  # vertex in units of the spacing from the middle point
        dip = (g0 > 0) & (g1 > 0) & (g2 > 0) & (curv > 0) & (np.abs(vert) <= 1) & (vmin < 0)
        if dip.any():
            k_dip = int(np.argmax(dip.any(axis=0))) + 1  # the interval left of the middle point
            k_cross = k_dip if k_cross is None else min(k_cross, k_dip)
    return k_cross


def _integrate_piece_cvodes(cl: CasadiLoop, t0, t1, y0, evs, on_point, out_times=None):
    """Integrate ``[t0, t1]`` until ``t1`` or the first event of ``evs`` (or divergence); returns
    ``(status, t_end, y_end, fired, counts)``, ``fired`` indexing ``evs`` and then the divergence
    indicator (index ``len(evs)``). ``on_point(t, y, p, t_out)`` sees every scan point reached (``p``
    the piece parameters; ``t_out`` the output time it is, or None). With ``out_times`` the span is cut
    so that the output times in ``[t0, t1)`` are scan points: one call up to the first, then calls over
    2^j output intervals (each CVODES restart costs accuracy, so not one call per output)."""
    c0 = dict(cl.counts)
    span = 1024 * cl.opts.scan_dt  # per call: a diverging loop is caught before it overflows
    segs = [(t0, t1, None)]
    if out_times is not None:
        tol = 1e-12 * max(1.0, abs(t1))
        outs = out_times[(out_times >= t0 - tol) & (out_times < t1 - tol)]
        if outs.size and abs(outs[0] - t0) <= tol:
            on_point(float(outs[0]), y0, cl.params(t0, t1 - t0), float(outs[0]))
            outs = outs[1:]
        if outs.size:
            segs = [(t0, outs[0], outs[:1])]
            i = 0
            c_max = max(1, int(span / max(outs[1] - outs[0], 1e-300))) if len(outs) > 1 else 1
            while i < len(outs) - 1:
                c = min(1 << int(np.log2(len(outs) - 1 - i)), 1 << int(np.log2(c_max)))
                segs.append((outs[i], outs[i + c], outs[i + 1 : i + c + 1]))
                i += c
            segs.append((outs[-1], t1, None))
    y = y0
    while segs:
        ta, tb, o = segs.pop(0)
        if o is None and tb - ta > span:
            segs.insert(0, (ta + span, tb, None))
            tb = ta + span
        res = _scan_cvodes(cl, float(ta), float(tb), y, evs, on_point, o)
        if res[0] == "retry":  # CVODES gave up (a blow-up past a bound, say): halve the span
            if o is None or len(o) == 1:
                mid = 0.5 * (ta + tb)
                segs[:0] = [(ta, mid, None), (mid, tb, o)]
            else:
                h = len(o) // 2
                segs[:0] = [(ta, o[h - 1], o[:h]), (o[h - 1], tb, o[h:])]
            continue
        if res[0] != "finished":
            return (*res, _diff(cl, c0))
        y = res[2]
    return "finished", t1, y, [], _diff(cl, c0)


def _scan_cvodes(cl: CasadiLoop, t0, t1, y0, evs, on_point, outs):
    """One CVODES call over ``[t0, t1]`` on a scan grid, then the event search; ``outs``: output times
    ending at ``t1``, equally spaced (every r-th scan point). Returns ``(status, t, y, fired)``; status
    ``"retry"`` asks for a shorter span."""
    rows = _indicator_rows(cl.loop, evs)
    L = t1 - t0
    c = 1 if outs is None else len(outs)
    r = 1
    while L / (c * r) > cl.opts.scan_dt and c * r < 8192:
        r *= 2
    m = c * r
    p = cl.params(t0, L)

    def failed(exc, t, y):
        return f"failed: {str(exc).splitlines()[0][:200]}", t, y.copy(), []

    try:
        Y = cl.run(m, y0, p)
    except RuntimeError as exc:
        if L > cl.opts.scan_dt / 16:
            return "retry", t0, y0, []
        return failed(exc, t0, y0)
    s = np.arange(m + 1) / m
    YY = np.hstack([y0[:, None], Y])
    Z = cl.zero(s, YY, p)[rows]
    done = 0  # scan points handed to on_point

    def emit(upto):
        nonlocal done
        for i in range(done + 1, upto + 1):
            on_point(t0 + L * s[i], YY[:, i], p, None if outs is None or i % r else float(outs[i // r - 1]))
        done = max(done, upto)

    while True:
        k = _first_crossing(Z[:, done:])
        if k is None:
            emit(m)
            return "finished", t1, Y[:, -1].copy(), []
        k += done
        emit(k - 1)
        # zoom on the bracketing interval (or the two around a dip) with 16 points, to event_tol
        dip = not (Z[:, k] <= 0).any()
        a, ya, b = s[k - 1], YY[:, k - 1], s[min(k + 1, m)] if dip else s[k]
        clean = False
        while True:
            sub = np.linspace(a, b, 17)
            pz = p.copy()
            pz[4 * cl.n], pz[4 * cl.n + 1] = t0 + L * a, L * (b - a)
            try:
                Ys = np.hstack([ya[:, None], cl.run(16, ya, pz)])
            except RuntimeError as exc:
                return failed(exc, t0 + L * a, ya)
            Zs = cl.zero(np.linspace(0.0, 1.0, 17), Ys, pz)[rows]
            j = _first_crossing(Zs)
            if j is None:
                clean = True
                break
            if not (Zs[:, j] <= 0).any():  # a dip: zoom on its two intervals
                a, ya, b = sub[j - 1], Ys[:, j - 1], sub[min(j + 1, 16)]
                continue
            a, ya, b, yb = sub[j - 1], Ys[:, j - 1], sub[j], Ys[:, j]
            if L * (b - a) <= cl.opts.event_tol * max(1.0, abs(t0 + L * b)):
                break
        if clean:  # the dip stays above zero: the first call's points stand; scan on past it
            emit(min(k + 1, m) if dip else k)
            continue
        fired = [i for i in range(len(rows)) if Zs[i, j - 1] >= 0 and Zs[i, j] <= 0]
        t_ev = t0 + L * b
        on_point(t_ev, yb, p, None)
        return "event", t_ev, yb.copy(), fired


def _diff(cl, c0):
    """``(nfev, njev, nlu)`` of ``cl`` since the counts ``c0``."""
    return tuple(cl.counts[k] - c0[k] for k in ("nfevals", "njevals", "nlinsetups"))
