"""One run's hybrid trajectory: its current mode, the events that change it, and the integration steps."""

from __future__ import annotations

import numpy as np

from servosynth.verification.sampled.events import EXPONENTS, earliest_root
from servosynth.verification.sampled.hybrid import Hybrid, Mode
from servosynth.verification.sampled.solution import FrictionEvent
from servosynth.verification.sampled.strategies import Stiff


class Run:
    """One simulation: integrates the hybrid plant interval by interval and logs events."""

    def __init__(self, hyb: Hybrid, dist, record: bool):
        self.h = hyb
        self.dist = dist
        self.events: list[FrictionEvent] = []
        self.n_events = 0
        self.n_stick = 0
        self.n_contact = 0
        # (t, z, mode key, hybrid): the hybrid changes with the duty under pwm_coast
        self.pieces: list[tuple[float, np.ndarray, tuple, Hybrid]] | None = [] if record else None

    def _log(self, old, new, t):
        nf = self.h.nf
        if old[nf:] != new[nf:]:
            self.n_contact += 1
        old, new = old[:nf], new[:nf]
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            if a == b:
                continue
            kind = "stick" if b == 0 else ("breakaway" if a == 0 else "reversal")
            if b == 0:
                self.n_stick += 1
            self.events.append(FrictionEvent(float(t), self.h.elements[i].name, kind))
        if old != new:
            self.n_events += 1

    def event(self, z, mode: Mode, row: int, t: float):
        h = self.h
        i = mode.ev_elem[row]
        forced = {}
        contact = mode.key[h.nf :]
        if mode.ev_kind[row] == "c":
            # the spring torque is continuous across the switch: the friction modes stay consistent
            contact = contact[: i - h.nf] + (mode.ev_to[row],) + contact[i - h.nf + 1 :]
            forced = {e: (s,) for e, s in enumerate(mode.key[: h.nf])}
        elif mode.ev_kind[row] == "v":
            z[h.vidx[i]] = 0.0
        else:
            lam = mode.Lam[mode.stuck.index(i)] @ z
            forced[i] = (-1 if lam > 0 else 1,)
        key = h.resolve(z, forced, contact)
        self._log(mode.key, key, t)
        new = h.mode(key)
        z[new.stuck_vidx] = 0.0
        if self.pieces is not None:
            self.pieces.append((t, z.copy(), key, h))
        return z, new

    def check_inputs(self, z, mode: Mode, t: float):
        """After an input jump: keep the mode if still consistent, else resolve it."""
        if self.pieces is not None:
            self.pieces.append((t, z.copy(), mode.key, self.h))
        if not mode.stuck or np.all(np.abs(mode.Lam @ z) <= mode.stuck_levels):
            return mode
        key = self.h.resolve(z, contact=mode.key[self.h.nf :])
        self._log(mode.key, key, t)
        new = self.h.mode(key)
        z[new.stuck_vidx] = 0.0
        if self.pieces is not None:
            self.pieces[-1] = (t, z.copy(), key, self.h)
        return new

    # ---- exact strategy
    def advance_exact(self, z, mode: Mode, t0: float, L: float, check: bool = True, quick: bool = True):
        """Advance ``L`` s from ``t0``; ``check``: first make sure a stuck mode still holds after
        an input jump (done here, after the quick test, because that test covers it); ``quick``
        False: the caller already found that the quick test fails."""
        hyb = self.h
        N = hyb.N
        g = mode.grids.get(L) or hyb.grid(mode, L)
        if not mode.n_ev or (quick and (g[5] @ z).min() > 0):
            return g[3] @ z, mode
        if check and mode.stuck:
            new = self.check_inputs(z, mode, t0)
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
            dip = (D[:-1] < 0) & (D[1:] > 0)
            if Gb.min() > 0 and not dip.any():  # the common case: nothing near an event
                z = EL @ z if pos == 0 else stack[m * N : (m + 1) * N] @ z
                break
            Ga, Da, Db = GD[:-1, :ne], D[:-1], D[1:]
            # sign change, or a dip between two positive values that the tangents say may cross 0
            flag = (Gb < 0) | ((Ga > 0) & (Gb == 0))
            flag |= dip & (np.minimum(Ga + Da * hstep, Gb - Db * hstep) < 0)
            rows = flag.any(axis=1)
            if not rows.any():
                z = stack[m * N : (m + 1) * N] @ z
                break
            i = int(np.argmax(rows))
            z, mode = self._fine(stack[i * N : (i + 1) * N] @ z, mode, t0 + (pos + i) * hstep, hstep)
            pos += i + 1
            if pos >= n_sub:
                break
            g = mode.grids.get(L) or hyb.grid(mode, L)
        if mode.stuck:
            z[mode.stuck_vidx] = 0.0
        return z, mode

    def _fine(self, z, mode: Mode, ta: float, L: float):
        N = self.h.N
        done = 0.0
        guard = 0
        while L - done > 1e-13 * L:
            guard += 1
            if guard > 10000:
                raise RuntimeError(f"friction events accumulate (Zeno) near t = {ta + done:.6g} s")
            rem = L - done
            TS = mode.taylors.get(L)
            if TS is None:
                TS = self.h.taylor(mode, L)
            V = (TS @ z).reshape(-1, N)
            if done:  # (rem / L)**k is exactly 1 on the first pass
                V *= ((rem / L) ** EXPONENTS[: V.shape[0]])[:, None]
            if not mode.n_ev:
                z = V.sum(axis=0)
                break
            g0 = mode.Phi @ z
            if g0.min() <= 0:
                az = np.abs(z)
                tol = 1e-12 * (mode.absPhi @ az + 1e-300)
                # a row sitting at 0 may start with a round-off slope (just broken away): only a
                # clearly negative slope means the mode is already left
                dtol = 1e-9 * (mode.absPhiM @ az + 1e-300)
                neg = np.flatnonzero((g0 < -tol) | ((g0 <= 0) & (mode.PhiM @ z < -dtol)))
                if neg.size:  # missed or inherited sign: resolve here
                    z, mode = self.event(z, mode, int(neg[0]), ta + done)
                    continue
            hit = earliest_root(V @ mode.Phi_T)
            if hit is None:
                z = V.sum(axis=0)
                break
            best, best_row = hit
            z = (best ** EXPONENTS[: V.shape[0]]) @ V
            done += best * rem
            z, mode = self.event(z, mode, best_row, ta + done)
        return z, mode

    # ---- stiff strategy
    def advance_stiff(self, z, mode: Mode, t0: float, L: float, opts: Stiff):
        from scipy.integrate import solve_ivp

        hyb = self.h
        na = hyb.na
        t, t1 = t0, t0 + L
        u = z[hyb.iu]
        dist = self.dist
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
            kw = {"jac": Mx} if opts.method in ("Radau", "BDF", "LSODA") else {}
            sol = solve_ivp(
                rhs,
                (t, t1),
                z[:na],
                method=opts.method,
                rtol=opts.rtol,
                atol=opts.atol,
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
            z, mode = self.event(z, mode, j, te)
            t = te
        if mode.stuck:
            z[mode.stuck_vidx] = 0.0
        return z, mode
