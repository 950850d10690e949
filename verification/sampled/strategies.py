"""Integration strategies of the sampled-data simulator: :class:`Exact` and :class:`Stiff`.

A strategy carries its behaviour: the driver hands it each hold interval (``interval``: the command is
in the state, advance ``L`` s, events located and the mode changed on the :class:`~.run.Run`), asks it
for the state between samples (``state_at``) and for its event-detection grid (``substeps``). It does
not branch on which strategy it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from servosynth.verification.sampled.events import EXPONENTS, earliest_roots, leaving_rows, substep_flags
from servosynth.verification.sampled.expm import expm_small

_MIN = np.minimum.reduce  # x.min() without its Python wrapper: once per hold interval


@dataclass(frozen=True)
class Exact:
    """Piecewise matrix-exponential integration (exact for piecewise-affine inputs).

    Within a mode the augmented state evolves by ``exp(M t)``; events are located on the Taylor series
    of that exact solution, summed to machine precision over one substep
    (:mod:`servosynth.verification.sampled.events`).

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

    def check(self, disturbance) -> None:
        """ValueError unless the disturbance is piecewise affine."""
        if disturbance.affine is None:
            raise ValueError("Exact() needs a constant, Step or Ramp disturbance; use solver=Stiff()")

    def interval(self, run, z, mode, t0: float, L: float):
        """The hold interval ``[t0, t0 + L)``, the command already in ``z``: ``(z, mode)`` at its end."""
        if run.breaks or run.record:
            if mode.stuck or run.record:
                mode = run.check_inputs(z, mode, t0)
            return run.across_breaks(z, mode, t0, L, lambda z, m, t, h: self.advance(run, z, m, t, h, False))
        return self.advance(run, z, mode, t0, L)

    def advance(self, run, z, mode, t0: float, L: float, check: bool = True):
        """Advance ``L`` s from ``t0``; ``check``: first make sure a stuck mode still holds after an input
        jump (done here, after the quick test, because that test covers it)."""
        hyb = run.h
        N = hyb.N
        g = mode.grids.get(L) or hyb.grid(mode, L)
        if not mode.n_ev or _MIN(g[5] @ z) > 0:
            return g[3] @ z, mode
        if check and mode.stuck:
            new = run.check_inputs(z, mode, t0)
            if new is not mode:
                mode = new
                g = mode.grids.get(L) or hyb.grid(mode, L)
        pos = 0
        while True:
            n_sub, hstep, stack, EL, W = g[:5]
            ne = mode.n_ev
            m = n_sub - pos
            GD = (W[: (m + 1) * 2 * ne] @ z).reshape(m + 1, 2 * ne)  # row 0 at z itself
            Gb = GD[1:, :ne]
            D = GD[:, ne:]
            if Gb.min() > 0 and not ((D[:-1] < 0) & (D[1:] > 0)).any():  # the common case: no event near
                z = EL @ z if pos == 0 else stack[m * N : (m + 1) * N] @ z
                break
            rows = substep_flags(GD[:-1, :ne], Gb, D[:-1], D[1:], hstep).any(axis=1)
            if not rows.any():
                z = stack[m * N : (m + 1) * N] @ z
                break
            i = int(np.argmax(rows))
            z, mode = self._fine(run, stack[i * N : (i + 1) * N] @ z, mode, t0 + (pos + i) * hstep, hstep)
            pos += i + 1
            if pos >= n_sub:
                break
            g = mode.grids.get(L) or hyb.grid(mode, L)
        if mode.stuck:
            z[mode.stuck_vidx] = 0.0
        return z, mode

    def _fine(self, run, z, mode, ta: float, L: float):
        """One flagged substep: events located on the Taylor polynomials of the exact solution."""
        N = run.h.N
        done = 0.0
        guard = 0
        while L - done > 1e-13 * L:
            guard += 1
            if guard > 10000:
                raise RuntimeError(f"friction events accumulate (Zeno) near t = {ta + done:.6g} s")
            rem = L - done
            TS = mode.taylors.get(L)
            if TS is None:
                TS = run.h.taylor(mode, L)
            V = (TS @ z).reshape(-1, N)
            if done:  # (rem / L)**k is exactly 1 on the first pass
                V *= ((rem / L) ** EXPONENTS[: V.shape[0]])[:, None]
            if not mode.n_ev:
                z = V.sum(axis=0)
                break
            g0 = mode.Phi @ z
            if g0.min() <= 0:
                az = np.abs(z)
                neg = np.flatnonzero(leaving_rows(g0, mode.PhiM @ z, mode.absPhi @ az, mode.absPhiM @ az))
                if neg.size:  # missed or inherited sign: resolve here
                    z, mode = run.event(z, mode, int(neg[0]), ta + done)
                    continue
            hit = earliest_roots((V @ mode.Phi_T)[None])
            if hit is None:
                z = V.sum(axis=0)
                break
            _, sigma, row = hit
            best = float(sigma[0])
            z = (best ** EXPONENTS[: V.shape[0]]) @ V
            done += best * rem
            z, mode = run.event(z, mode, int(row[0]), ta + done)
        return z, mode

    def state_at(self, run, piece, t: float, cache: dict):
        """The state at ``t`` from a trajectory piece ``(t_p, z_p, key, hybrid)`` that holds it."""
        t_p, z_p, key, h_p = piece
        dt = t - t_p
        if dt == 0.0:
            return z_p
        ck = (id(h_p), key, round(dt, 12))
        E = cache.get(ck)
        if E is None:
            E = cache[ck] = expm_small(h_p.mode(key).M * dt)
        return E @ z_p

    def substeps(self, hyb, mode, L: float) -> int:
        """Event-detection substeps per hold interval of length ``L`` in ``mode``."""
        return hyb.grid(mode, L)[0]


@dataclass(frozen=True)
class Stiff:
    """scipy ``solve_ivp`` with terminal events between samples (any disturbance function)."""

    rtol: float = 1e-8
    atol: float = 1e-10
    method: str = "Radau"
    max_substep: ClassVar[None] = None  # no event-detection grid (the hybrid keeps its default)

    @property
    def name(self) -> str:
        return f"stiff ({self.method}, rtol={self.rtol:g}, atol={self.atol:g})"

    def check(self, disturbance) -> None:
        """Any disturbance function is integrated."""

    def interval(self, run, z, mode, t0: float, L: float):
        """The hold interval ``[t0, t0 + L)``, the command already in ``z``: ``(z, mode)`` at its end."""
        z[run.h.iD] = run.dist(t0)
        if mode.stuck or run.record:
            mode = run.check_inputs(z, mode, t0)
        return run.across_breaks(z, mode, t0, L, lambda z, m, t, h: self.advance(run, z, m, t, h))

    def advance(self, run, z, mode, t0: float, L: float):
        """Advance ``L`` s from ``t0``, stopping at each event (terminal events of ``solve_ivp``)."""
        from scipy.integrate import solve_ivp

        hyb = run.h
        na = hyb.na
        t, t1 = t0, t0 + L
        u = z[hyb.iu]
        dist = run.dist
        guard = 0
        while t1 - t > 1e-13 * max(L, 1e-300):
            guard += 1
            if guard > 10000:
                raise RuntimeError(f"friction events accumulate (Zeno) near t = {t:.6g} s")
            Mx, Mw, Phi = mode.M[:na, :na], mode.M[:na, na:], mode.Phi

            def w(tt, u=u):
                return np.array([u, dist(tt), 0.0, 1.0])

            def rhs(tt, x, Mx=Mx, Mw=Mw):
                return Mx @ x + Mw @ w(tt)

            evs = []
            for j in range(Phi.shape[0]):

                def ev(tt, x, j=j, Phi=Phi):
                    return Phi[j, :na] @ x + Phi[j, na:] @ w(tt)

                ev.terminal, ev.direction = True, -1
                evs.append(ev)
            kw = {"jac": Mx} if self.method in ("Radau", "BDF", "LSODA") else {}
            sol = solve_ivp(
                rhs,
                (t, t1),
                z[:na],
                method=self.method,
                rtol=self.rtol,
                atol=self.atol,
                events=evs or None,
                **kw,
            )
            if sol.status == -1:
                raise RuntimeError(f"solve_ivp failed: {sol.message}")
            hit = [(te[0], j) for j, te in enumerate(sol.t_events or []) if te.size]
            if not hit:
                z[:na] = sol.y[:, -1]
                t = t1
                break
            te, j = min(hit)
            z[:na] = sol.y_events[j][0]
            z[hyb.iD] = dist(te)
            z, mode = run.event(z, mode, j, te)
            t = te
        if mode.stuck:
            z[mode.stuck_vidx] = 0.0
        return z, mode

    def state_at(self, run, piece, t: float, cache: dict):
        """The state at ``t`` from a trajectory piece ``(t_p, z_p, key, hybrid)`` that holds it."""
        from scipy.integrate import solve_ivp

        t_p, z_p, key, h_p = piece
        zt = z_p.copy()
        if t - t_p > 0:
            m, na, dist = h_p.mode(key), h_p.na, run.dist
            sol = solve_ivp(
                lambda s, x, m=m, u=z_p[h_p.iu]: (
                    m.M[:na, :na] @ x + m.M[:na, na:] @ np.array([u, dist(s), 0.0, 1.0])
                ),
                (t_p, t),
                z_p[:na],
                method=self.method,
                rtol=self.rtol,
                atol=self.atol,
            )
            zt[:na] = sol.y[:, -1]
        return zt

    def substeps(self, hyb, mode, L: float) -> int:
        """No fixed grid: ``solve_ivp`` chooses its steps."""
        return 0
