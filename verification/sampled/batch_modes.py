"""Every friction mode of every plant of a lockstep batch, built at once as stacked arrays."""

from __future__ import annotations

import itertools

import numpy as np

from servosynth.verification.sampled.expm import expm_batch, taylor_terms
from servosynth.verification.sampled.hybrid import Hybrid


class BatchModes:
    """Every friction mode of every plant of a batch, as stacked arrays indexed by ``plant * nk + mode``.

    Modes are listed in the scalar ``resolve``'s candidate order (fewest sliding elements first), so the
    first consistent candidate and the least violation pick the same mode. Event rows of a mode are the
    scalar mode's (sliding velocities, then both holding-torque margins of each stuck element), padded to
    ``2 n_elements`` with the constant state, which never reaches 0.
    """

    def __init__(self, hybs: list[Hybrid], T: float, d0: float):
        h0 = hybs[0]
        R, N, na, ne = len(hybs), h0.N, h0.na, len(h0.elements)
        i1 = h0.i1
        vidx = h0.vidx
        keys = sorted(itertools.product((0, 1, -1), repeat=ne), key=lambda k: sum(1 for s in k if s))
        nk, E2 = len(keys), 2 * ne
        kv = np.array(keys, int).reshape(nk, ne)
        levels = np.array([h.levels for h in hybs]).reshape(R, ne)
        cols = np.array([h.cols for h in hybs]).reshape(R, ne, na)
        Fb = np.array([h.F_base for h in hybs])
        M = np.zeros((R, nk, N, N))
        Lam = np.zeros((R, nk, ne, N))
        Phi = np.zeros((R, nk, E2, N))
        Phi[..., i1] = 1.0
        ev_elem = np.full((nk, E2), -1)
        ev_force = np.zeros((nk, E2), bool)  # holding-torque row (breakaway) rather than velocity row
        for q, key in enumerate(keys):
            F = Fb.copy()
            for i, s in enumerate(key):
                if s:
                    F[:, :, i1] -= s * levels[:, i, None] * cols[:, i]
            stuck = [i for i, s in enumerate(key) if s == 0]
            if stuck:
                vs = vidx[stuck]
                ES = cols[:, stuck].transpose(0, 2, 1)
                Ls = -np.linalg.inv(ES[:, vs, :]) @ F[:, vs, :]
                F = F + ES @ Ls
                F[:, vs, :] = 0.0
                Lam[:, q, stuck] = Ls
            M[:, q, :na] = F
            M[:, q, h0.iD, h0.id1] = 1.0
            r = 0
            for i, s in enumerate(key):
                if s:
                    Phi[:, q, r, :] = 0.0
                    Phi[:, q, r, vidx[i]] = s
                    ev_elem[q, r] = i
                    r += 1
            for j, i in enumerate(stuck):
                for sg in (1.0, -1.0):
                    row = -sg * Ls[:, j]
                    row[:, i1] += levels[:, i]
                    Phi[:, q, r] = row
                    ev_elem[q, r], ev_force[q, r] = i, True
                    r += 1
        PhiM = Phi @ M
        n_sub = np.array([max(1, int(np.ceil(T / h.h_max - 1e-9))) if ne else 1 for h in hybs])
        hstep = T / n_sub
        X = M * hstep[:, None, None, None]
        Qn = R * nk
        ET = np.ascontiguousarray(np.swapaxes(expm_batch(X).reshape(Qn, N, N), 1, 2))
        # substep powers B_j = E B_(j-1) as the scalar grid builds them, transposed:
        # B_j^T = B_(j-1)^T E^T (the same products)
        nb = int(n_sub.max()) + 1
        # (Qn, N, nb, N): B_j^T side by side, so z @ [B_0^T B_1^T ...] is one product per run
        BT = np.empty((Qn, N, nb, N))
        BT[:, :, 0] = np.eye(N)
        BT[:, :, 1] = ET
        for j in range(2, nb):
            np.matmul(BT[:, :, j - 1], ET, out=BT[:, :, j])
        self.Kt = taylor_terms(X.reshape(Qn, N, N))
        self.keys, self.kv, self.nk, self.ne, self.E2, self.N = keys, kv, nk, ne, E2, N
        self.nb = nb
        self.key_index = {k: i for i, k in enumerate(keys)}
        self.stuckm = kv == 0
        self.ev_elem, self.ev_force = ev_elem, ev_force
        self.vidx = vidx
        self.levels = levels
        self.scale = np.abs(cols[:, np.arange(ne), vidx]) * levels + 1e-300
        self.n_sub, self.hstep = n_sub, hstep
        self.nx, self.iD, self.i1, self.d0 = h0.iu + 1, h0.iD, h0.i1, d0
        # every product below is a row vector times a stacked matrix (z @ A.T): stored transposed
        t = lambda A: np.ascontiguousarray(np.swapaxes(A, -1, -2))  # noqa: E731
        self.BT, self.XT = BT, t(X.reshape(Qn, N, N))
        self._quick = np.empty((Qn, self.nx, (3 * nb - 2) * E2))  # filled per mode on first use
        self._quick_c = np.empty((Qn, (3 * nb - 2) * E2))
        self._quick_done = np.zeros(Qn, bool)
        self.PhiT = t(Phi.reshape(Qn, E2, N))
        self.PhiMT = t(PhiM.reshape(Qn, E2, N))
        self.PPT = np.concatenate([self.PhiT, self.PhiMT], axis=2)
        self.absPhiT, self.absPhiMT = np.abs(self.PhiT), np.abs(self.PhiMT)
        self.LamT = t(Lam.reshape(Qn, ne, N))
        # holding torques and signed friction-velocity accelerations of every mode of a plant, for resolve
        acc = M[:, :, vidx, :] * kv[None, :, :, None]  # times the direction each element slides
        self.LMT = t(np.concatenate([Lam, acc], axis=1).reshape(R, 2 * nk * ne, N))

    def quick_rows(self, q):
        """The scalar quick test of modes ``q``, transposed (n_q, nx, rows), and its constant offset: event
        values on the substep grid and both tangents of every substep, all > 0 => no event in the sample
        (a plant with fewer substeps than the batch's most tests a little past its sample end)."""
        new = np.unique(q[~self._quick_done[q]])
        if new.size:
            E2 = self.E2
            h = self.hstep[new // self.nk][:, None, None]
            PT, PMT = self.PhiT[new], self.PhiMT[new]
            rows = np.concatenate([PT, PT + h * PMT, PT - h * PMT], axis=2)[:, None]
            B = self.BT[new].transpose(0, 2, 1, 3) @ rows
            B = B.transpose(0, 2, 1, 3)  # (n, N, nb, 3 E2): values, + tangents, - tangents
            QT = np.concatenate(
                [B[:, :, :, :E2], B[:, :, :-1, E2 : 2 * E2], B[:, :, 1:, 2 * E2 :]], axis=2
            ).reshape(new.size, self.N, -1)
            self._quick[new] = QT[:, : self.nx]
            self._quick_c[new] = QT[:, self.iD] * self.d0 + QT[:, self.i1]
            self._quick_done[new] = True
        return self._quick[q], self._quick_c[q]
