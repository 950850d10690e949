"""The hybrid plant of a sampled-data run: friction and gear-contact modes, their generators and caches.

Within a sample interval each mode (stuck / sliding + / sliding - per friction element, in contact on
either side or apart per gear play) has affine dynamics on the augmented state ``[x, (y_lag), u, D, D',
1]``; a :class:`Hybrid` builds each mode's generator and event rows once and keeps the exponentials of
its substep grid, reused across runs on the same unchanged plant (:func:`hybrid_for`).
"""

from __future__ import annotations

import itertools
import weakref
from dataclasses import dataclass, field

import numpy as np

from servosynth.plants.linear import LinearPlant
from servosynth.verification.sampled.events import consistent, violations
from servosynth.verification.sampled.expm import expm_small, taylor_stack


@dataclass
class Mode:
    key: tuple[int, ...]
    M: np.ndarray  # (N, N) augmented generator
    Lam: np.ndarray  # (n_stuck, N) holding torques of the stuck elements
    stuck: tuple[int, ...]
    Phi: np.ndarray  # (n_ev, N) event functions (>0 inside the mode)
    PhiM: np.ndarray
    ev_elem: tuple[int, ...]
    ev_kind: tuple[str, ...]
    stuck_mask: np.ndarray
    stuck_levels: np.ndarray
    stuck_vidx: np.ndarray  # velocity indices of the stuck elements
    LM: np.ndarray  # (2 n_friction, N): holding torque and signed acceleration rows per element
    ev_to: tuple = ()  # per event row: the contact state it switches to (None: a friction event)
    grids: dict = field(default_factory=dict)
    taylors: dict = field(default_factory=dict)

    def __post_init__(self):
        self.n_ev = self.Phi.shape[0]
        self.PhiPhiM_T = np.vstack([self.Phi, self.PhiM]).T.copy()
        self.Phi_T = self.Phi.T.copy()
        self.absPhi, self.absPhiM = np.abs(self.Phi), np.abs(self.PhiM)


class Hybrid:
    """Augmented plant ``z = [x, (y_lag), u, D, D', 1]`` and its modes.

    A mode key is one entry per friction element (0 stuck, +-1 sliding that way) followed by one per
    gear-backlash element (+-1 in contact on that side, 0 apart)."""

    def __init__(self, plant: LinearPlant, friction: bool, sensor_lag: float | None, max_substep, A=None):
        A, B, C = plant.A if A is None else A, plant.B, plant.C
        if B.shape[1] != 1 or C.shape[0] != 1:
            raise ValueError("simulate() handles SISO plants (one input column, one output row)")
        n = A.shape[0]
        na = n + (1 if sensor_lag else 0)
        self.n, self.na, self.N = n, na, na + 4
        self.iu, self.iD, self.id1, self.i1 = na, na + 1, na + 2, na + 3
        Aa = np.zeros((na, na))
        Aa[:n, :n] = A
        if sensor_lag:
            Aa[n, :n] = C[0] / sensor_lag
            Aa[n, n] = -1.0 / sensor_lag
        pad = lambda v: np.concatenate([np.asarray(v, float).ravel(), np.zeros(na - n)])  # noqa: E731
        Ed = pad(plant.E_disturbance) if plant.E_disturbance is not None else np.zeros(na)
        self.F_base = np.zeros((na, self.N))
        self.F_base[:, :na] = Aa
        self.F_base[:, self.iu] = pad(B[:, 0])
        self.F_base[:, self.iD] = Ed
        # a zero level exerts no torque at any velocity; kept, its stuck test |λ| <= 0 would divide by 0
        self.elements = tuple(e for e in plant.friction if e.level > 0) if friction else ()
        self.cols = np.array([pad(e.column) for e in self.elements]).reshape(len(self.elements), na)
        self.vidx = np.array([e.velocity_index for e in self.elements], int)
        self.levels = np.array([float(e.level) for e in self.elements])
        # the deceleration a friction level alone gives its velocity: the unit of a wrong-way acceleration
        self.scale = np.abs(self.cols[np.arange(len(self.elements)), self.vidx]) * self.levels + 1e-300
        contacts = tuple(g for g in plant.gear_backlash if g.width > 0)
        self.contacts = contacts
        self.nf = len(self.elements)
        self.gdef = np.array([pad(g.deflection) for g in contacts]).reshape(len(contacts), na)
        self.gcol = np.array([pad(g.torque_column()) for g in contacts]).reshape(len(contacts), na)
        self.ghalf = np.array([0.5 * float(g.width) for g in contacts])
        self.C = C[0]
        self.lag = sensor_lag
        self._modes: dict[tuple[int, ...], Mode] = {}
        # candidate modes per option pattern, grouped by how many slide (fewest first), and their
        # Mode.LM rows stacked per group
        self._cands: dict[tuple, list] = {}
        self._stacks: dict[tuple, np.ndarray] = {}
        if max_substep:
            self.h_max = max_substep
        else:
            rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if n else 0.0
            if sensor_lag:
                rho = max(rho, 1.0 / sensor_lag)
            self.h_max = 0.5 / rho if rho > 0 else np.inf
        self.n_expm = 0

    # ---- modes
    def mode(self, key: tuple[int, ...]) -> Mode:
        m = self._modes.get(key)
        if m is None:
            m = self._modes[key] = self._build(key)
        return m

    def _build(self, key):
        na, N, nf = self.na, self.N, self.nf
        F = self.F_base.copy()
        for j, s in enumerate(key[nf:]):
            # A holds the spring in contact: remove b/2 of its deflection there, all of it apart
            if s:
                F[:, self.i1] -= s * self.ghalf[j] * self.gcol[j]
            else:
                F[:, :na] -= np.outer(self.gcol[j], self.gdef[j])
        key_f = key[:nf]
        for i, s in enumerate(key_f):
            if s:
                F[:, self.i1] -= s * self.levels[i] * self.cols[i]
        stuck = tuple(i for i, s in enumerate(key_f) if s == 0)
        Lam = np.zeros((0, N))
        if stuck:
            ES = self.cols[list(stuck)].T  # (na, ns)
            PS = np.zeros((len(stuck), na))
            PS[np.arange(len(stuck)), self.vidx[list(stuck)]] = 1.0
            G = PS @ ES
            Gi = np.linalg.inv(G)
            Lam = -Gi @ PS @ F
            F = F + ES @ Lam  # projection: stuck velocities have zero derivative
            F[self.vidx[list(stuck)], :] = 0.0
        M = np.zeros((N, N))
        M[:na] = F
        M[self.iD, self.id1] = 1.0
        rows, elem, kind, to = [], [], [], []
        for i, s in enumerate(key_f):
            if s:
                r = np.zeros(N)
                r[self.vidx[i]] = s
                rows.append(r)
                elem.append(i)
                kind.append("v")
                to.append(None)
        for j, i in enumerate(stuck):
            for sg in (1.0, -1.0):  # level - lambda > 0 and level + lambda > 0
                r = -sg * Lam[j].copy()
                r[self.i1] += self.levels[i]
                rows.append(r)
                elem.append(i)
                kind.append("f")
                to.append(None)
        for j, s in enumerate(key[nf:]):
            # in contact on side s: s delta - b/2 > 0 (then apart); apart: b/2 - sg delta > 0 (then sg)
            for sg in (s,) if s else (1, -1):
                r = np.zeros(N)
                r[:na] = sg * self.gdef[j] * (1 if s else -1)
                r[self.i1] = -self.ghalf[j] if s else self.ghalf[j]
                rows.append(r)
                elem.append(nf + j)
                kind.append("c")
                to.append(0 if s else sg)
        Phi = np.array(rows).reshape(len(rows), N)
        mask = np.array([s == 0 for s in key_f], bool)
        # holding torques (stuck) and accelerations times the direction of sliding, per element
        LM = np.zeros((2, nf, N))
        for j, i in enumerate(stuck):
            LM[0, i] = Lam[j]
        for i, s in enumerate(key_f):
            if s:
                LM[1, i] = s * M[self.vidx[i]]
        return Mode(
            key,
            M,
            Lam,
            stuck,
            Phi,
            Phi @ M,
            tuple(elem),
            tuple(kind),
            mask,
            self.levels[list(stuck)],
            self.vidx[list(stuck)],
            LM.reshape(2 * nf, N),
            tuple(to),
        )

    def grid(self, mode: Mode, L: float):
        """``(n_sub, h, [I; E(h); ...; E(n_sub h)], E(L), W)`` for an interval of length ``L``;
        ``W`` stacks ``[Phi; Phi M] E(k h)``: all event values and slopes on the grid at once."""
        g = mode.grids.get(L)
        if g is None:
            n_sub = max(1, int(np.ceil(L / self.h_max - 1e-9))) if mode.n_ev else 1
            h = L / n_sub
            E = expm_small(mode.M * h)
            self.n_expm += 1
            blocks = [np.eye(self.N), E]
            for _ in range(n_sub - 1):
                blocks.append(E @ blocks[-1])
            Bk = np.array(blocks)
            N = self.N
            W = (mode.PhiPhiM_T.T @ Bk).reshape(-1, N)
            # quick test: event values at all grid points and both tangents of every substep
            # positive => no event in the interval (a subset of the full test below)
            Ph, PhM = mode.Phi, mode.PhiM
            Q = np.concatenate(
                [
                    (Ph @ Bk).reshape(-1, N),
                    ((Ph + h * PhM) @ Bk[:-1]).reshape(-1, N),
                    ((Ph - h * PhM) @ Bk[1:]).reshape(-1, N),
                ]
            )
            g = mode.grids[L] = (n_sub, h, Bk.reshape(-1, N), blocks[-1], W, Q)
        return g

    def taylor(self, mode: Mode, h: float) -> np.ndarray:
        ts = mode.taylors.get(h)
        if ts is None:
            ts = mode.taylors[h] = taylor_stack(mode.M, h)
        return ts

    # ---- consistency
    def contact_state(self, z) -> tuple[int, ...]:
        """Contact part of the mode key at ``z`` from the deflections (on a boundary: apart)."""
        if not self.contacts:
            return ()
        d = self.gdef @ z[: self.na]
        return tuple(
            int(np.sign(v) if abs(v) > h else 0) for v, h in zip(d.tolist(), self.ghalf, strict=True)
        )

    def resolve(self, z, forced: dict[int, tuple[int, ...]] | None = None, contact=None) -> tuple[int, ...]:
        """The consistent mode at ``z``; friction elements with ``v == 0`` are free (stuck
        preferred); ``contact``: the gear-backlash part (default: from the deflections)."""
        forced = forced or {}
        contact = self.contact_state(z) if contact is None else tuple(contact)
        opts = []
        for i in range(len(self.elements)):
            v = z[self.vidx[i]]
            if i in forced:
                opts.append(forced[i])
            elif v == 0.0:
                opts.append((0, 1, -1))
            else:
                opts.append((1 if v > 0 else -1,))
        ck = (tuple(opts), contact)
        groups = self._cands.get(ck)
        if groups is None:
            keys = sorted(itertools.product(*opts), key=lambda k: sum(1 for s in k if s))
            by = itertools.groupby(keys, key=lambda k: sum(1 for s in k if s))
            groups = self._cands[ck] = [[k + contact for k in g] for _, g in by]
        if len(groups) == 1 and len(groups[0]) == 1:
            return groups[0][0]
        # group by group (fewest sliding first): the modes of later groups need not be built
        free = z[self.vidx] == 0.0
        seen, viols = [], []
        for g, keys in enumerate(groups):
            LM = self._stacks.get((ck, g))
            if LM is None:
                LM = self._stacks[ck, g] = np.vstack([self.mode(k).LM for k in keys])
            la = (LM @ z).reshape(len(keys), 2, self.nf)
            viol = violations(la[:, 0], la[:, 1], free, self.levels, self.scale)
            ok = consistent(viol)
            if ok.any():
                return keys[int(ok.argmax())]
            seen += keys
            viols.append(viol)
        return seen[int(np.concatenate(viols).argmin())]  # none consistent: the least violating


_HYBRID_CACHE: dict[tuple, tuple] = {}
_HYBRID_CACHE_SIZE = 32


def plant_fingerprint(plant: LinearPlant) -> tuple:
    fr = tuple((e.name, e.velocity_index, float(e.level), np.array(e.column, float)) for e in plant.friction)
    Ed = None if plant.E_disturbance is None else plant.E_disturbance.copy()
    gb = tuple(
        (float(g.width), float(g.stiffness), np.array(g.deflection, float), np.array(g.column, float))
        for g in plant.gear_backlash
    )
    return plant.A.copy(), plant.B.copy(), plant.C.copy(), Ed, fr, gb


def same_fingerprint(a: tuple, b: tuple) -> bool:
    def eq(x, y):
        if isinstance(x, tuple):
            return (
                isinstance(y, tuple) and len(x) == len(y) and all(eq(u, v) for u, v in zip(x, y, strict=True))
            )
        if x is None or y is None:
            return x is y
        if isinstance(x, np.ndarray):
            return isinstance(y, np.ndarray) and x.shape == y.shape and bool(np.array_equal(x, y))
        return x == y

    return eq(a, b)


def hybrid_for(plant: LinearPlant, friction: bool, sensor_lag, max_substep) -> Hybrid:
    """The plant's :class:`Hybrid`, reused from an earlier call on the same (unchanged) plant
    object: its modes, exponentials and Taylor stacks are functions of the plant alone, so reuse
    gives the same bits."""
    key = (id(plant), bool(friction), sensor_lag, max_substep)
    hit = _HYBRID_CACHE.get(key)
    if hit is not None:
        ref, fp, hyb = hit
        if ref() is plant and same_fingerprint(fp, plant_fingerprint(plant)):
            return hyb
    hyb = Hybrid(plant, friction, sensor_lag, max_substep)
    try:
        ref = weakref.ref(plant)
    except TypeError:
        return hyb
    if len(_HYBRID_CACHE) >= _HYBRID_CACHE_SIZE:
        _HYBRID_CACHE.pop(next(iter(_HYBRID_CACHE)))
    _HYBRID_CACHE[key] = (ref, plant_fingerprint(plant), hyb)
    return hyb


def content_key(plant: LinearPlant) -> tuple:
    """:func:`plant_fingerprint` as a hashable key (arrays as shape and bytes)."""

    def key(x):
        if isinstance(x, tuple):
            return tuple(key(v) for v in x)
        return (x.shape, x.tobytes()) if isinstance(x, np.ndarray) else x

    return key(plant_fingerprint(plant))
