"""Lockstep simulation of one controller on many plants (Monte-Carlo and sweeps over plant parameters).

:func:`simulate_batch` runs :func:`~servosynth.verification.sampled.simulate` (``Exact`` solver) of many
plants of one structure at once. Every friction mode of every plant is built up front
(:class:`~.batch_modes.BatchModes`). Each sample, the quick test clears most runs with one product per
run and the rest of the sample is one more; the runs with a possible friction event in the sample
(stick, breakaway, reversal) go together through the event kernel the scalar run uses
(:mod:`.events`), vectorised across runs: the substep grid test, the Taylor polynomials of the event
functions over the flagged substep, their earliest root, the consistent mode after the event
(candidates in the scalar order), and the rest of the substep and of the sample in the new mode. The
events are therefore the scalar run's: the same sequence of modes, the same times to round-off. A run
whose event search in one substep takes too many steps takes that sample through the scalar code.

What a sample costs is the number of numpy calls of these steps (a few hundred when some run has an
event), nearly the same for 100 runs as for 1000: batch as many runs as fit.
"""

from __future__ import annotations

import time

import numpy as np

from servosynth.plants.linear import as_plant
from servosynth.verification.sampled.batch_modes import BatchModes
from servosynth.verification.sampled.chain import ARRAY, Pipe, Start
from servosynth.verification.sampled.events import (
    EXPONENTS,
    earliest_roots,
    leaving_rows,
    pick,
    substep_flags,
    violations,
)
from servosynth.verification.sampled.hybrid import Hybrid
from servosynth.verification.sampled.options import LoopOptions
from servosynth.verification.sampled.run import Disturbance, Run
from servosynth.verification.sampled.simulate import simulate
from servosynth.verification.sampled.solution import EVENT_KINDS, FrictionEvent, SimulationStats, Solution
from servosynth.verification.sampled.strategies import Exact

# past this many event-search steps in one substep a run is handed to the scalar code (which stops Zeno runs)
_MAX_STEPS = 200


def _rv(z, AT):
    """Batched products ``A[i] @ z[i]`` from the transposed stack ``AT``."""
    return np.matmul(z[:, None, :], AT)[:, 0]


class _Lockstep:
    """The hybrid state of all runs (mode per run, event logs) and one sample's advance of all of them."""

    def __init__(self, hybs: list[Hybrid], T: float, d0: float):
        self.hybs = hybs
        self.T = T
        self.md = md = BatchModes(hybs, T, d0)
        R = self.R = len(hybs)
        self.names = tuple(e.name for e in hybs[0].elements)
        self.key = np.zeros(R, int)
        self.n_events = np.zeros(R, int)
        self.n_stick = np.zeros(R, int)
        self.n_expm = np.full(R, md.nk)  # one substep exponential per mode, built up front
        self.n_fallback = 0
        n_rows = (3 * md.nb - 2) * md.E2
        self.QTc = np.empty((R, md.nx, n_rows))
        self.qcc = np.empty((R, n_rows))
        self.ETc = np.empty((R, md.N, md.N))
        self._events: list[tuple] = []  # (run, t, element, kind) arrays, in order of occurrence
        self._staged: list[tuple] = []
        ramp = EXPONENTS[: md.Kt]
        self._kpow = ramp
        self._inv_fact = 1.0 / np.cumprod(np.maximum(ramp, 1.0))

    def _refresh(self, idx):
        md = self.md
        q = idx * md.nk + self.key[idx]
        self.QTc[idx], self.qcc[idx] = md.quick_rows(q)
        self.ETc[idx] = md.BT[q, :, md.n_sub[idx]]

    def start(self, Z):
        """Initial modes (the scalar ``simulate``'s start: stuck where it can be, counted as stuck)."""
        idx = np.arange(self.R)
        self.key = self._resolve(idx, Z, None, None)
        self.n_stick += self.md.stuckm[self.key].sum(axis=1)
        self._zero_stuck(idx, Z)
        self._refresh(idx)

    def events(self) -> list[tuple[FrictionEvent, ...]]:
        """Each run's friction events, in order."""
        out: list[list] = [[] for _ in range(self.R)]
        if self._events:
            r, t, i, k = (np.concatenate(a) for a in zip(*self._events, strict=True))
            o = np.argsort(r, kind="stable")
            for rr, tt, ii, kk in zip(*(a[o].tolist() for a in (r, t, i, k)), strict=True):
                out[rr].append(FrictionEvent(tt, self.names[ii], EVENT_KINDS[kk]))
        return [tuple(e) for e in out]

    def _zero_stuck(self, idx, z):
        vs = self.md.vidx
        stuck = self.md.stuckm[self.key[idx]]
        if stuck.any():
            z[:, vs] = np.where(stuck, 0.0, z[:, vs])

    def _resolve(self, idx, z, felem, fval):
        """The scalar ``Hybrid.resolve`` for runs ``idx`` at states ``z``; ``felem``/``fval``: an element
        per run forced to slide that way (-1: none)."""
        md = self.md
        kv = md.kv[None]
        v = z[:, md.vidx]
        free = (v == 0.0)[:, None, :]
        ok = free | (kv == np.where(v > 0, 1, -1)[:, None, :])
        if felem is not None:
            fm = np.arange(md.ne)[None, :] == felem[:, None]
            ok = np.where(fm[:, None, :], kv == fval[:, None, None], ok)
        allowed = ok.all(axis=2)
        lam, sacc = _rv(z, md.LMT[idx]).reshape(idx.size, 2, md.nk, md.ne).transpose(1, 0, 2, 3)
        lev, scale = md.levels[idx][:, None, :], md.scale[idx][:, None, :]
        return pick(violations(lam, sacc, free, lev, scale), allowed)

    def _log(self, idx, old, new, t):
        md = self.md
        ko, kn = md.kv[old], md.kv[new]
        ch = ko != kn
        s, i = np.nonzero(ch)
        if not s.size:
            return
        self.n_events[idx] += ch.any(axis=1)
        stick = kn[s, i] == 0
        np.add.at(self.n_stick, idx[s[stick]], 1)
        kind = np.where(stick, 0, np.where(ko[s, i] == 0, 1, 2))
        self._staged.append((idx[s], t[s], i, kind))

    def _event(self, idx, z, rows, t):
        """The scalar ``Run.event`` for runs ``idx`` leaving their mode by event row ``rows`` at ``t``."""
        md = self.md
        old = self.key[idx]
        elem = md.ev_elem[old, rows]
        force = md.ev_force[old, rows]
        s = np.arange(idx.size)
        lam = _rv(z, md.LamT[idx * md.nk + old])[s, elem]
        vel = ~force
        z[s[vel], md.vidx[elem[vel]]] = 0.0
        new = self._resolve(idx, z, np.where(force, elem, -1), np.where(lam > 0, -1, 1))
        self._log(idx, old, new, t)
        self.key[idx] = new
        self._zero_stuck(idx, z)

    def advance(self, Z: np.ndarray, tk: float) -> np.ndarray:
        """All runs' states one sample on from ``Z`` (R, N) at ``tk`` (command already in ``Z``)."""
        md = self.md
        Znew = _rv(Z, self.ETc)
        if md.ne == 0:
            return Znew
        # the quick test of every run; the others get the full grid test and the event search
        idx = np.flatnonzero((_rv(Z[:, : md.nx], self.QTc) + self.qcc).min(axis=1) <= 0)
        if not idx.size:
            return Znew
        key0, ev0, st0 = self.key.copy(), self.n_events.copy(), self.n_stick.copy()
        self._staged = []
        z = Z[idx]
        q = idx * md.nk + self.key[idx]
        # a command jump can push a stuck element's holding torque past its level: it breaks away at tk
        bad = (md.stuckm[self.key[idx]] & (np.abs(_rv(z, md.LamT[q])) > md.levels[idx])).any(axis=1)
        if bad.any():
            b, chk = np.flatnonzero(bad), idx[bad]
            old = self.key[chk]
            zb = z[b]
            new = self._resolve(chk, zb, None, None)
            self._log(chk, old, new, np.full(chk.size, tk))
            self.key[chk] = new
            self._zero_stuck(chk, zb)
            z[b] = zb
            q[b] = chk * md.nk + new
        Fs, Bend = self._grid_test(idx, z, q, np.zeros(idx.size, int))
        if Bend is not None:
            Znew[Bend[0]] = Bend[1]
        fb: list[int] = []
        while Fs is not None:
            # one pass of the event search, then the grid test of the rest of the sample for runs
            # whose event substep ended before the sample's end
            Fs, done_f, Bs, fall = self._fine_step(Fs, tk)
            fb.extend(fall)
            if done_f is not None:
                Znew[done_f[0]] = done_f[1]
            if Bs is not None:
                bi, bz, bpos = Bs
                nF, Bend = self._grid_test(bi, bz, bi * md.nk + self.key[bi], bpos)
                if Bend is not None:
                    Znew[Bend[0]] = Bend[1]
                Fs = _cat(Fs, nF)
        if self._staged:
            ev = [np.concatenate(a) for a in zip(*self._staged, strict=True)]
            if fb:
                keep = ~np.isin(ev[0], fb)
                ev = [a[keep] for a in ev]
            self._events.append(tuple(ev))
        for r in fb:  # undecided here: the scalar event code, from the sample start
            self.n_events[r], self.n_stick[r] = ev0[r], st0[r]
            self._scalar(r, Z[r], key0[r], tk, Znew)
        changed = np.flatnonzero(self.key != key0)
        if changed.size:
            self._refresh(changed)
        return Znew

    def _scalar(self, r, z0, key0, tk, Znew):
        md = self.md
        self.n_fallback += 1
        hyb = self.hybs[r]
        run = Run(hyb, Disturbance.of(self.md.d0), record=False)
        n0 = hyb.n_expm
        z, mode = Exact().advance(run, z0.copy(), hyb.mode(md.keys[key0]), tk, self.T)
        self.n_expm[r] += hyb.n_expm - n0
        Znew[r] = z
        self.key[r] = md.key_index[mode.key]
        self.n_events[r] += run.n_events
        self.n_stick[r] += run.n_stick
        if run.events:
            el = {name: j for j, name in enumerate(self.names)}
            self._events.append(
                (
                    np.full(len(run.events), r),
                    np.array([e.t for e in run.events]),
                    np.array([el[e.element] for e in run.events]),
                    np.array([EVENT_KINDS.index(e.kind) for e in run.events]),
                )
            )

    def _grid_test(self, idx, z, q, pos):
        """The scalar grid test from substep ``pos`` on: runs with a flagged substep enter the event search
        at its start; the others end the sample (returned as (runs, states))."""
        md = self.md
        m = md.n_sub[idx] - pos
        nbl = int(m.max()) + 1
        # the states on the substep grid
        zs = np.matmul(z[:, None, :], md.BT[q].reshape(idx.size, md.N, -1))
        zs = zs.reshape(idx.size, md.nb, md.N)[:, :nbl]
        GD = zs @ md.PPT[q]
        G, D = GD[:, :, : md.E2], GD[:, :, md.E2 :]
        h = md.hstep[idx][:, None, None]
        flag = substep_flags(G[:, :-1], G[:, 1:], D[:, :-1], D[:, 1:], h)
        sub = flag.any(axis=2) & (np.arange(nbl - 1)[None, :] < m[:, None])
        hit = sub.any(axis=1)
        end = None
        if not hit.all():
            e = np.flatnonzero(~hit)
            ze = zs[e, m[e]]
            self._zero_stuck(idx[e], ze)
            end = idx[e], ze
        if not hit.any():
            return None, end
        h_ = np.flatnonzero(hit)
        i = sub[h_].argmax(axis=1)
        n = h_.size
        return (idx[h_], zs[h_, i], pos[h_] + i, np.zeros(n), np.zeros(n, int)), end

    def _fine_step(self, Fs, tk):
        """One pass of :meth:`Exact._fine`'s loop for every run in the event search."""
        md = self.md
        idx, z, pos, done, cnt = Fs
        q = idx * md.nk + self.key[idx]
        L = md.hstep[idx]
        rem = L - done
        f, Kt = idx.size, md.Kt
        # Taylor terms (X^k / k!) z of the exact solution over the substep, scaled to what remains of it
        XT = md.XT[q]
        U = np.empty((f, Kt, md.N))
        U[:, 0] = z
        for k in range(1, Kt):
            np.matmul(U[:, k - 1 : k], XT, out=U[:, k : k + 1])
        V = U * ((rem / L)[:, None] ** self._kpow * self._inv_fact)[:, :, None]
        PT = md.PhiT[q]
        g0 = np.matmul(z[:, None, :], PT)[:, 0]
        ev_row = np.full(f, -1)
        low = np.flatnonzero(g0.min(axis=1) <= 0)
        if low.size:  # a row at or below 0 at the start: a missed or inherited sign is resolved here
            ql, zl, gl = q[low], z[low], g0[low]
            az = np.abs(zl)
            size_g, size_s = _rv(az, md.absPhiT[ql]), _rv(az, md.absPhiMT[ql])
            neg = leaving_rows(gl, _rv(zl, md.PhiMT[ql]), size_g, size_s)
            has = neg.any(axis=1)
            ev_row[low[has]] = neg[has].argmax(axis=1)
        inh = ev_row >= 0
        hit = earliest_roots(V @ PT)
        sigma, root = np.ones(f), np.zeros(f, bool)
        if hit is not None:
            rr, sigma[hit[0]], row = hit
            root[rr] = ~inh[rr]
            ev_row[rr[root[rr]]] = row[root[rr]]
        # the state at the root, or at the substep end where no root (sums of the terms)
        s_end = np.where(root, sigma, 1.0)
        z_end = np.matmul((s_end[:, None] ** self._kpow)[:, None, :], V)[:, 0]
        z = np.where(inh[:, None], z, z_end)
        done = np.where(root, done + sigma * rem, done)
        evs = np.flatnonzero(inh | root)
        if evs.size:
            ze = z[evs]
            self._event(idx[evs], ze, ev_row[evs], tk + pos[evs] * L[evs] + done[evs])
            z[evs] = ze
        cnt = cnt + 1
        und = cnt > _MAX_STEPS  # handed to the scalar event code, from the sample start
        fall = idx[und].tolist() if und.any() else []
        going = (inh | root) & ~und & (L - done > 1e-13 * L)
        ended = ~(going | und)
        nF = None
        if going.any():
            nF = idx[going], z[going], pos[going], done[going], cnt[going]
        done_f = toB = None
        if ended.any():
            e = np.flatnonzero(ended)
            npos = pos[e] + 1
            last = npos >= md.n_sub[idx[e]]
            if last.any():
                zl = z[e[last]]
                self._zero_stuck(idx[e[last]], zl)
                done_f = idx[e[last]], zl
            if not last.all():
                toB = idx[e[~last]], z[e[~last]], npos[~last]
        return nF, done_f, toB, fall


def _cat(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return tuple(np.concatenate([x, y]) for x, y in zip(a, b, strict=True))


def _batch_controller(controller, R: int):
    """``(state, step)`` advancing ``R`` copies of ``controller`` at once: ``step(S, y, r)`` with
    ``y``, ``r`` of shape (R,) returns ``(u, S')``. A :class:`DelayedOutputController` is stepped as
    columns with its own operation order (the same bits as R scalar calls); any other controller is
    called once per run."""
    from servosynth.synthesis.delayed_output import DelayedOutputController

    if type(controller) is DelayedOutputController:
        s = controller.structure
        m, nd, h, T, k = s.n_integrators, s.n_delays, s.h, s.T, controller._k

        def step(S, y, r):
            u = k[0] * y
            for i in range(1, nd + 1):
                u = u + k[i] * S[:, m + i * h - 1]
            for j in range(m):
                u = u + k[nd + 1 + j] * S[:, j]
            nxt = np.empty_like(S)
            for j in range(m - 1):
                nxt[:, j] = S[:, j] + T * S[:, j + 1]
            nxt[:, m - 1] = S[:, m - 1] + T * (y - r)
            if s.buffer_length:
                nxt[:, m] = y
                nxt[:, m + 1 :] = S[:, m:-1]
            return -u, nxt

        def init(y):
            return np.array([controller.initial_state(v) for v in y])

        return init, step

    def init(y):
        return [controller.initial_state(v) for v in y]

    def step(S, y, r):
        out = [controller.step(st, yy, rr) for st, yy, rr in zip(S, y.tolist(), r.tolist(), strict=True)]
        return np.array([o[0] for o in out], float), [o[1] for o in out]

    return init, step


def simulate_batch(
    plants,
    controller,
    reference,
    t_final: float,
    *,
    loop: LoopOptions | None = None,
    x0=None,
    max_substep: float | None = None,
) -> list[Solution]:
    """:func:`~servosynth.verification.sampled.simulate` (``Exact`` solver) of one controller on many
    plants in lockstep.

    All runs advance together, sample by sample; the friction events of all runs are located together by
    the scalar run's event kernel (see the module docstring), so each result equals
    ``simulate(plants[i], ...)`` to round-off, events included (a decision within round-off of an event
    boundary may differ). For
    Monte-Carlo runs and sweeps over plant parameters. All plants need the same state, input and
    friction-element structure. ``loop`` as for :func:`simulate`, with a constant disturbance (N·m) and no
    computational delay; run ``r`` draws its sensor noise from seed ``loop.noise_seed + r``. No
    ``output_dt``. ``stats.wall_time_s`` is the batch wall time divided by the runs;
    ``stats.n_matrix_exponentials`` counts every mode of the plant (all are built up front). Plants with
    gear backlash (contact modes) run one at a time through ``simulate``. Memory: about
    ``3**n_elements * 16 * (n_sub + 4) * N**2`` bytes per plant (80 kB for Kim's joint: 9 modes, 6
    substeps, 8 augmented states).

    Returns
    -------
    list of Solution
        One per plant, in order.
    """
    wall0 = time.perf_counter()
    plants = [as_plant(p) for p in plants]
    R = len(plants)
    if R == 0:
        return []
    T = float(controller.T)
    loop = loop or LoopOptions()
    if loop.computational_delay:
        raise ValueError("simulate_batch has no computational delay; use simulate")
    if not np.isscalar(loop.disturbance):
        raise ValueError("simulate_batch takes a constant disturbance only; use simulate")
    if loop.pwm_coast:
        raise ValueError(
            "simulate_batch has no coast-mode PWM (its dynamics change with the duty); use simulate"
        )
    sensor_lag = loop.sensor_lag
    solver = Exact(max_substep)
    hybs = [Hybrid(p, loop.friction, sensor_lag, max_substep) for p in plants]
    if any(h.contacts for h in hybs):
        # gear-backlash contact modes are not in the lockstep event search: one at a time, exactly
        return [
            simulate(
                p, controller, reference, t_final, loop=_run_loop(loop, r), x0=x0, solver=Exact(max_substep)
            )
            for r, p in enumerate(plants)
        ]
    h0 = hybs[0]
    n, N, ne = h0.n, h0.N, len(h0.elements)
    if any((h.n, h.N, len(h.elements)) != (n, N, ne) or not np.array_equal(h.vidx, h0.vidx) for h in hybs):
        raise ValueError("simulate_batch needs plants of one structure (states, friction elements)")
    d0 = float(loop.disturbance)
    K = int(np.floor(t_final / T + 1e-9))

    Z = np.zeros((R, N))
    if x0 is not None:
        Z[:, :n] = np.asarray(x0, float).ravel()
    Cs = np.array([h.C for h in hybs])
    if sensor_lag:
        Z[:, n] = np.einsum("ri,ri->r", Cs, Z[:, :n])
    Z[:, h0.i1] = 1.0
    Z[:, h0.iD] = d0
    sim = _Lockstep(hybs, T, d0)
    sim.start(Z)

    Czs = np.zeros((R, N))
    Czs[:, :n] = Cs
    ts = np.arange(K + 1) * T
    xs = np.empty((K + 1, R, n))
    ymeas = np.empty((K + 1, R))
    ucmd = np.empty((K + 1, R))
    uapp = np.empty((K + 1, R))
    rs = np.asarray(reference(ts), float) * np.ones(K + 1)
    stuck_s = np.zeros((K + 1, R, ne), bool)
    c_init, c_step = _batch_controller(controller, R)
    cstate = None
    start = Start(K + 1, R, 0.0, T)
    measure = Pipe(loop, ("sample",), ARRAY, start)
    command = Pipe(loop, ("command", "amplifier"), ARRAY, start)
    measured, commanded = bool(measure), bool(command)
    iu = h0.iu
    stuckm = sim.md.stuckm
    for k in range(K + 1):
        xs[k] = Z[:, :n]
        stuck_s[k] = stuckm[sim.key]
        ym = Z[:, n].copy() if sensor_lag else np.einsum("rj,rj->r", Czs, Z)
        if measured:
            ym = measure(ym, k)
        ymeas[k] = ym
        if cstate is None:
            cstate = c_init(ym)
        u, cstate = c_step(cstate, ym, np.full(R, rs[k]))
        ucmd[k] = u
        if commanded:
            u = command(u, k)
        uapp[k] = u
        if k == K:
            break
        Z[:, iu] = u
        Z = sim.advance(Z, k * T)

    wall = (time.perf_counter() - wall0) / R
    names = tuple(e.name for e in h0.elements)
    events = sim.events()
    out = []
    for r, (hyb, p) in enumerate(zip(hybs, plants, strict=True)):
        stats = SimulationStats(
            solver=solver.name,
            n_samples=K + 1,
            n_friction_events=int(sim.n_events[r]),
            n_stick_intervals=int(sim.n_stick[r]),
            n_matrix_exponentials=int(sim.n_expm[r]),
            substeps_per_interval=int(sim.md.n_sub[r]),
            wall_time_s=wall,
        )
        x = xs[:, r].copy()
        out.append(
            Solution(
                t=ts,
                x=x,
                y=x @ hyb.C,
                u=uapp[:, r].copy(),
                r=rs,
                sample_times=ts,
                stats=stats,
                u_command=ucmd[:, r].copy(),
                y_measured=ymeas[:, r].copy(),
                stuck=stuck_s[:, r].copy(),
                events=events[r],
                friction_names=names,
                state_names=tuple(p.state_names),
                T=T,
                computational_delay=0.0,
            )
        )
    return out


def _run_loop(loop: LoopOptions, r: int) -> LoopOptions:
    """Run ``r``'s options in a batch: its own noise stream (seed ``noise_seed + r``)."""
    return loop.replace(noise_seed=loop.noise_seed + r) if loop.sensor_noise else loop
