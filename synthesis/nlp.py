"""Gain NLPs as numpy data: blocks of costs and constraints with exact derivatives, and their NLP.

A problem states its costs and constraints as blocks (:class:`Block`: values, Jacobians, weighted
Hessians in numpy), :class:`GainNLP` stacks them into one NLP over the gains (an epigraph for a
worst case, slacks for the elastic problem), and :class:`servosynth.synthesis.ipopt.IpoptDriver`
solves any :class:`NumpyNLP`. Nothing here imports CasADi.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class NumpyNLP(Protocol):
    """``min f(x)  s.t.  lbg <= g(x) <= ubg,  lbx <= x <= ubx``; all arrays are numpy."""

    n_x: int
    n_g: int

    def f(self, x: np.ndarray) -> float: ...  # NaN where the model is undefined (IPOPT steps back)

    def grad_f(self, x: np.ndarray) -> np.ndarray: ...

    def g(self, x: np.ndarray) -> np.ndarray: ...

    def jac_g(self, x: np.ndarray) -> np.ndarray: ...  # (n_g, n_x)

    def hess_lag(self, x: np.ndarray, sigma: float, lam: np.ndarray) -> np.ndarray: ...


class Block(Protocol):
    """A vector function of the gains ``K`` with exact first derivatives and a weighted Hessian.

    ``lower <= value(K) <= upper`` when used as a constraint; a block may cache its last point.
    """

    name: str
    size: int
    lower: np.ndarray
    upper: np.ndarray

    def value(self, K: np.ndarray) -> np.ndarray: ...

    def jacobian(self, K: np.ndarray) -> np.ndarray: ...  # (size, p)

    def hessian(self, K: np.ndarray, lam: np.ndarray) -> np.ndarray: ...  # sum_i lam_i d2 value_i, (p, p)


def fd_row_hessians(jacobian, K: np.ndarray, rel_step: float = 1e-7) -> np.ndarray:
    """Hessians ``d2 g_i``, shape ``(m, p, p)``, by forward differences of an exact Jacobian
    (symmetrised; about 1e-7 relative, ample for the Newton model of a constraint's curvature)."""
    K = np.asarray(K, float)
    J0 = jacobian(K)
    cols = []
    for j in range(K.size):
        h = rel_step * max(1.0, abs(K[j]))
        e = np.zeros(K.size)
        e[j] = h
        cols.append((jacobian(K + e) - J0) / h)  # d(dg/dK)/dK_j, (m, p)
    H = np.stack(cols, axis=2)
    return 0.5 * (H + H.transpose(0, 2, 1))


class GainNLP:
    """The NLP over gains ``K`` (and an epigraph level ``t`` for a worst case) built from blocks.

    ``objective="sum"``: minimise ``sum_i w_i c_i(K)`` over the cost blocks ``c_i`` (size 1 each).
    ``objective="worst"``: minimise ``t`` subject to ``c_i(K) <= t`` (variables ``x = [K, t]``).
    Every constraint block adds ``lower <= b(K) <= upper``. Values outside a cost's domain (an
    unstable loop) are NaN, which makes IPOPT shorten its step.

    ``elastic=True`` is the best-compromise problem of an infeasible design: every block with
    ``soft = True`` gets one slack ``s_b >= 0`` (in units of its ``slack_scale``, e.g. the
    requirement's own limit) that widens its bounds, ``lower - s_b <= b(K) <= upper + s_b``, and the
    objective becomes ``sum_b s_b + elastic_weight * (the objective above)``.

    Costs and constraints should be scaled to order one. A block's curvature is left out of the
    Hessian of the Lagrangian when ``max |lam_i| * |d2 b|`` (the norm last computed, per row for
    blocks with ``row_hessians``) is below ``curvature_tol`` times the norm of the objective's
    Hessian: an interior-point iterate gives every row a multiplier near ``mu/slack``, and the
    curvature of rows far from their bounds changes the steps little and can cost the most.
    """

    def __init__(
        self,
        p,
        costs,
        constraints=(),
        *,
        objective="sum",
        weights=None,
        curvature_tol=1e-4,
        elastic=False,
        elastic_weight=1e-3,
    ):
        self.p = p
        self.costs = list(costs)
        self.constraints = list(constraints)
        self.objective = objective
        self.weights = np.ones(len(self.costs)) if weights is None else np.asarray(weights, float)
        self.curvature_tol = curvature_tol
        self.epigraph = objective == "worst"
        self.elastic = elastic
        self.elastic_weight = elastic_weight
        soft = [elastic and getattr(b, "soft", False) for b in self.constraints]
        self.soft_blocks = [b for b, f in zip(self.constraints, soft, strict=True) if f]
        self.n_s = len(self.soft_blocks)
        self.n_x = p + (1 if self.epigraph else 0) + self.n_s
        r = len(self.costs) if self.epigraph else 0
        self._layout = []  # per block: (rows, entries, sign, slack column or None)
        lo, up = [np.full(r, -np.inf)], [np.zeros(r)]
        k = 0
        for b, f in zip(self.constraints, soft, strict=True):
            bl = np.broadcast_to(np.asarray(b.lower, float), (b.size,))
            bu = np.broadcast_to(np.asarray(b.upper, float), (b.size,))
            if not f:
                ent, sign, col = np.arange(b.size), np.zeros(b.size), None
                lo.append(bl)
                up.append(bu)
            else:
                iu, il = np.flatnonzero(np.isfinite(bu)), np.flatnonzero(np.isfinite(bl))
                ent = np.concatenate([iu, il])
                sign = np.concatenate([-np.ones(iu.size), np.ones(il.size)])
                lo.append(np.concatenate([np.full(iu.size, -np.inf), bl[il]]))
                up.append(np.concatenate([bu[iu], np.full(il.size, np.inf)]))
                col = self.n_x - self.n_s + k
                k += 1
            self._layout.append((slice(r, r + ent.size), ent, sign * getattr(b, "slack_scale", 1.0), col))
            r += ent.size
        self.n_g = r
        self.lbg, self.ubg = np.concatenate(lo), np.concatenate(up)
        self.lbx = np.concatenate([np.full(self.n_x - self.n_s, -np.inf), np.zeros(self.n_s)])
        self.ubx = np.full(self.n_x, np.inf)
        self._curv = [np.full(b.size, np.inf) for b in self.constraints]  # |d2 b| last seen

    def split(self, x):
        """``(K, t, s)`` from ``x`` (``t`` None without an epigraph)."""
        x = np.asarray(x, float)
        t = x[self.p] if self.epigraph else None
        return x[: self.p], t, x[self.n_x - self.n_s :]

    # values ------------------------------------------------------------------------------------
    def cost_values(self, K) -> np.ndarray:
        return np.array([float(c.value(K)[0]) for c in self.costs])

    def _objective(self, K, t):
        if self.epigraph:
            return float(t)
        v = float(self.weights @ self.cost_values(K))
        return v if np.isfinite(v) else np.nan

    def f(self, x):
        K, t, s = self.split(x)
        v = self._objective(K, t)
        return float(np.sum(s)) + self.elastic_weight * v if self.elastic else v

    def grad_f(self, x):
        K, _, _ = self.split(x)
        g = np.zeros(self.n_x)
        if self.epigraph:
            g[self.p] = 1.0
        else:
            g[: self.p] = sum(w * c.jacobian(K)[0] for w, c in zip(self.weights, self.costs, strict=True))
        if self.elastic:
            g *= self.elastic_weight
            g[self.n_x - self.n_s :] = 1.0
        return g

    def g(self, x):
        K, t, s = self.split(x)
        parts = []
        if self.epigraph:
            c = self.cost_values(K)
            parts.append(np.where(np.isfinite(c), c - t, np.nan))
        for b, (_, ent, sign, col) in zip(self.constraints, self._layout, strict=True):
            v = np.asarray(b.value(K), float).reshape(b.size)[ent]
            parts.append(v if col is None else v + sign * x[col])
        return np.concatenate(parts + [[]])

    def jac_g(self, x):
        K, _, _ = self.split(x)
        Jg = np.zeros((self.n_g, self.n_x))
        if self.epigraph:
            for i, c in enumerate(self.costs):
                Jg[i, : self.p] = c.jacobian(K)[0]
                Jg[i, self.p] = -1.0
        for b, (rows, ent, sign, col) in zip(self.constraints, self._layout, strict=True):
            Jg[rows, : self.p] = np.asarray(b.jacobian(K)).reshape(b.size, self.p)[ent]
            if col is not None:
                Jg[rows, col] = sign
        return Jg

    def hess_lag(self, x, sigma, lam):
        K, _, _ = self.split(x)
        H = np.zeros((self.n_x, self.n_x))
        Hk = H[: self.p, : self.p]
        if self.epigraph:
            for i, c in enumerate(self.costs):
                if lam[i] != 0.0:
                    Hk += c.hessian(K, lam[i : i + 1])
        else:
            s = sigma * (self.elastic_weight if self.elastic else 1.0)
            for w, c in zip(self.weights, self.costs, strict=True):
                Hk += c.hessian(K, np.array([s * w]))
        scale = np.linalg.norm(Hk) + 1e-300
        for i, (b, (rows, ent, _, _)) in enumerate(zip(self.constraints, self._layout, strict=True)):
            lb = np.zeros(b.size)
            np.add.at(lb, ent, lam[rows])
            weight = np.abs(lb) * np.where(lb != 0.0, self._curv[i], 0.0)
            if not np.any(weight > self.curvature_tol * scale):
                continue
            if hasattr(b, "row_hessians"):
                Hr = b.row_hessians(K)
                self._curv[i] = np.linalg.norm(Hr, axis=(1, 2))
                Hk += np.einsum("i,ijk->jk", lb, Hr)
            else:
                Hb = b.hessian(K, lb)
                self._curv[i] = np.full(b.size, np.linalg.norm(Hb) / np.max(np.abs(lb)))
                Hk += Hb
        return H
