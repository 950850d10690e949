"""Constraint blocks of the plant-set NLP: step-response samples, sensitivity peak, limit-cycle amplitude.

Each block gives values, exact Jacobians and the curvature of ``lam' g`` for
:class:`servosynth.synthesis.nlp.GainNLP`; a soft block can be relaxed by the elastic problem (one
slack per block, in units of ``slack_scale``).
"""

from __future__ import annotations

import numpy as np

from servosynth.synthesis.delayed_output import AugmentedLoop, DelayedOutputController
from servosynth.synthesis.describing_function import friction_element, predict_limit_cycles
from servosynth.synthesis.describing_function.limit_cycles import sensitivity_at
from servosynth.synthesis.nlp import fd_row_hessians
from servosynth.synthesis.plant_set_design.figures import input_loop_frequency_response

BACK_OFF = 1e-6
"""Relative margin by which the NLP rows sit inside each requirement's limit, so that a converged
point (IPOPT's feasibility tolerance is about 1e-8) meets the limit itself when it is checked."""


class StepSamples:
    """Samples ``y_1 .. y_n`` of the unit-step response of ``Acl(K)`` and their exact derivatives.

    ``z_{k+1} = Acl z_k + Br`` from ``z_0 = 0``, ``y_k = C z_k``. By doubling,
    ``z_{k+m} = Acl^m z_k + z_m`` fills the samples in ``log2 n`` block products, and its
    derivative ``dz_{k+m} = d(Acl^m) z_k + Acl^m dz_k + dz_m`` (with
    ``d(Acl^2m) = d(Acl^m) Acl^m + Acl^m d(Acl^m)``, ``dAcl/dK_j = -Bu S_j``) gives the Jacobian.
    The Hessian of ``lam' y`` comes from the adjoint of the recursion,
    ``H = -sum_k beta_k (M_k + M_k')`` with ``M_k = S dz_k/dK`` and
    ``beta_k = sum_j lam_{k+1+j} C Acl^j Bu`` (a correlation with the impulse response). A test
    holds all of it to CasADi's AD of the step-by-step recursion. The last point is kept.
    """

    def __init__(self, loop: AugmentedLoop, n: int):
        self.loop, self.n = loop, int(n)
        self._key = None

    def _forward(self, K, derivatives: bool):
        # an unstable trial point overflows A^m: the samples go inf/NaN and IPOPT steps back from them
        with np.errstate(over="ignore", invalid="ignore"):
            return self._forward_unchecked(K, derivatives)

    def _forward_unchecked(self, K, derivatives: bool):
        key = np.asarray(K, float).tobytes()
        if key != self._key:
            self._key, self._J = key, None
            self._A = self.loop.closed_loop(K)
            if not derivatives:  # a line-search trial point needs the samples only
                Z, P = self.loop.Br[:, None].copy(), self._A
                while Z.shape[1] < self.n:
                    Z = np.hstack([Z, P @ Z + Z[:, -1:]])
                    P = P @ P
                self._y = self.loop.C @ Z[:, : self.n]
        if derivatives and self._J is None:
            lp, n, A = self.loop, self.n, self._A
            p = lp.S.shape[0]
            Z = lp.Br[:, None].copy()  # columns z_1 .. z_m
            D = np.zeros((p, A.shape[0], 1))  # dz_k/dK_j
            X = lp.Bu[:, None].copy()  # columns A^i Bu, i = 0 .. m-1 (impulse response)
            P, dP = A, -np.einsum("a,jb->jab", lp.Bu, lp.S)  # A^m and d(A^m)/dK_j
            while Z.shape[1] < n:
                D = np.concatenate([D, dP @ Z + P @ D + D[:, :, -1:]], axis=2)
                Z = np.hstack([Z, P @ Z + Z[:, -1:]])
                X = np.hstack([X, P @ X])
                dP = dP @ P + P @ dP
                P = P @ P
            self._y = lp.C @ Z[:, :n]
            self._J = (lp.C @ D[:, :, :n]).T  # (n, p)
            self._M = np.concatenate([np.zeros((1, p, p)), (lp.S @ D[:, :, : n - 1]).transpose(2, 1, 0)])
            self._h = lp.C @ X[:, :n]  # C A^i Bu
        return self

    def value(self, K):
        return self._forward(K, False)._y

    def jacobian(self, K):
        return self._forward(K, True)._J

    def hessian(self, K, lam):
        """``sum_k lam_k d2 y_k / dK2`` for ``lam`` over all ``n`` samples."""
        self._forward(K, True)
        n = self.n
        beta = np.correlate(np.asarray(lam, float), self._h, mode="full")[n - 1 :]  # sum_j lam[i+j] h[j]
        H = -np.einsum("k,kij->ij", beta, self._M)
        return H + H.T


class StepRowsBlock:
    """Rows ``rows`` of a :class:`StepSamples` with bounds, as a soft constraint block."""

    soft = True

    def __init__(self, response: StepSamples, rows, lower, upper, name, slack_scale):
        self.response, self.rows = response, np.asarray(rows, int)
        self.size = self.rows.size
        self.lower = np.broadcast_to(np.asarray(lower, float), (self.size,)).copy()
        self.upper = np.broadcast_to(np.asarray(upper, float), (self.size,)).copy()
        self.name, self.slack_scale = name, float(slack_scale)

    def value(self, K):
        return self.response.value(K)[self.rows]

    def jacobian(self, K):
        return self.response.jacobian(K)[self.rows]

    def hessian(self, K, lam):
        full = np.zeros(self.response.n)
        full[self.rows] = lam
        return self.response.hessian(K, full)


class SensitivityBlock:
    """Rows ``|1 + L(e^{jwT})|^2 >= 1/Ms^2`` on a frequency grid up to Nyquist: quadratic in the
    gains, so value, gradient and Hessian are exact (the bound holds at the grid; the reported
    margins come from the exact ones)."""

    soft = True

    def __init__(self, loop: AugmentedLoop, T: float, Ms: float, n: int = 400, name="sensitivity"):
        w = np.pi / T * np.geomspace(1e-3, 0.999, n)
        self.g = input_loop_frequency_response(loop, T, w)
        self.size, self.name = n, name
        self.lower = np.full(n, (1 - BACK_OFF) ** -2 / Ms**2)
        self.upper = np.full(n, np.inf)
        self.slack_scale = 1.0 / Ms**2
        self.omega = w

    def value(self, K):
        return np.abs(1.0 + self.g @ np.asarray(K, float)) ** 2

    def jacobian(self, K):
        return 2.0 * np.real(np.conj(1.0 + self.g @ np.asarray(K, float))[:, None] * self.g)

    def hessian(self, K, lam):
        return 2.0 * np.real(np.einsum("i,ij,ik->jk", lam, self.g, np.conj(self.g)))


class LimitCycleBlock:
    """The largest predicted stable limit-cycle amplitude ``M1`` divided by ``scale`` (one row).

    Zero, with zero gradient, where no stable intersection exists. Curvature by differences of the
    exact gradient, asked for only when the row is near active.
    """

    soft = True
    size = 1
    slack_scale = 1.0

    def __init__(self, plant, structure, scale: float, cut: str, name="limit_cycle"):
        self.plant, self.structure, self.scale, self.cut, self.name = (
            plant,
            structure,
            float(scale),
            cut,
            name,
        )
        self.lower, self.upper = np.array([-np.inf]), np.array([1.0 - BACK_OFF])
        self._key = None

    def prediction(self, K):
        key = np.asarray(K, float).tobytes()
        if key != self._key:
            c = DelayedOutputController(self.structure, np.asarray(K, float))
            stable = [p for p in predict_limit_cycles(self.plant, c, cut=self.cut) if p.stable]
            self._key, self._pred, self._grad = key, max(stable, key=lambda p: p.M1, default=None), None
        return self._pred

    def value(self, K):
        pr = self.prediction(K)
        return np.array([0.0 if pr is None else pr.M1 / self.scale])

    def jacobian(self, K):
        K = np.asarray(K, float)
        pr = self.prediction(K)
        if self._grad is None:
            if pr is None:
                self._grad, self._sens = np.zeros(K.size), None
            else:
                c = DelayedOutputController(self.structure, K)
                F = friction_element(self.plant, self.cut).level
                self._sens = sensitivity_at(self.plant, c, pr.omega, pr.M, F, self.cut)[1]
                self._grad = self._sens.dM1_dK / self.scale
        return self._grad.reshape(1, -1)

    def _gradient_near(self, k):
        """Gradient at gains ``k`` next to the current point ``K``, at the intersection moved to
        first order, ``(w, ln M) + d(w, ln M)/dK (k - K)`` (off the exact root by O(|k - K|^2),
        so a difference quotient of these gradients is the Hessian to O(|k - K|), with no root
        solve per difference)."""
        pr, s = self._pred, self._sens
        if pr is None:
            return np.zeros((1, k.size))
        d = k - self._K
        c = DelayedOutputController(self.structure, k)
        F = friction_element(self.plant, self.cut).level
        w, M = pr.omega + s.domega_dK @ d, pr.M * np.exp(s.dlnM_dK @ d)
        return (sensitivity_at(self.plant, c, w, M, F, self.cut)[1].dM1_dK / self.scale).reshape(1, -1)

    def row_hessians(self, K):
        K = np.asarray(K, float)
        self.jacobian(K)
        self._K = K
        return fd_row_hessians(self._gradient_near, K)

    def hessian(self, K, lam):
        return float(lam[0]) * self.row_hessians(K)[0]
