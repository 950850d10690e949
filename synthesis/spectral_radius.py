"""Smooth constraints that hold every closed-loop eigenvalue of the delayed-output loop inside a disc.

The degenerate optimum of the literal cost (8) drifts an integrator mode to the unit circle, so the
design bounds the closed-loop spectral radius (:func:`default_max_spectral_radius` says by how much
and why). Two real eigenvalues meeting on the bound form a Jordan block where neither is
differentiable; :func:`disc_constraints` bounds their sum and product instead (Jury rows) and every
further leading mode by its modulus, with exact gradients, and :class:`DiscBlock` hands the rows to
:class:`servosynth.synthesis.nlp.GainNLP`.
"""

from __future__ import annotations

import numpy as np

from servosynth.synthesis.delayed_output import AugmentedLoop
from servosynth.synthesis.nlp import fd_row_hessians


def default_max_spectral_radius(T: float, settling_time: float | None) -> tuple[float, str]:
    """The bound and why: a mode with |λ| above ``exp(-4T/Ts)`` cannot decay into a 2 % band
    within the settling time ``Ts`` once a disturbance excites it; without ``Ts``, 0.99."""
    if settling_time:
        return float(np.exp(-4.0 * T / settling_time)), (
            f"exp(-4T/Ts) with Ts = {settling_time:g} s: the slowest mode's envelope e^(-t/tau) "
            "reaches 2 % (4 tau) within the settling time"
        )
    return 0.99, "default 0.99 (no settling-time requirement given)"


def leading_modes(loop: AugmentedLoop, K: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``q`` largest squared eigenvalue moduli of ``Acl(K)``, one per real mode or conjugate
    pair, and their exact gradients ``d|λ|²/dK`` from first-order perturbation
    ``dλ = wᵀ dA v / (wᵀ v)``."""
    return _leading_modes(loop, _eig(loop.closed_loop(K)), q)


def _eig(Acl):
    """Eigenvalues with right and left eigenvectors from one LAPACK call."""
    from scipy.linalg import eig

    lam, vl, vr = eig(Acl, left=True, right=True, check_finite=False)
    return lam, vr, vl.conj()  # w' A = lam w' with w = conj(vl)


def _leading_modes(loop, eigs, q):
    lam, V, W = eigs
    keep = [i for i in range(lam.size) if lam[i].imag >= -1e-12 * max(1.0, abs(lam[i]))]
    keep.sort(key=lambda i: -abs(lam[i]))
    keep = keep[:q]
    vals = np.zeros(q)
    grads = np.zeros((q, loop.S.shape[0]))
    for r, i in enumerate(keep):
        v, w = V[:, i], W[:, i]
        dlam = -(w @ loop.Bu) * (loop.S @ v) / (w @ v)  # dAcl/dK_j = -Bu S_j
        vals[r] = abs(lam[i]) ** 2
        grads[r] = 2.0 * np.real(np.conj(lam[i]) * dlam)
    return vals, grads


def disc_constraints(loop: AugmentedLoop, K: np.ndarray, rmax: float, q: int):
    """Smooth constraints ``g(K) <= 0`` that hold iff every eigenvalue has modulus <= rmax.

    The optimum of the degenerate literal cost puts two real closed-loop eigenvalues together on
    the bound, where each eigenvalue alone is not differentiable (a Jordan block). Their sum ``s``
    and product ``p`` are: they come from the leading invariant subspace of an ordered real Schur
    form. Both roots of ``z² − s z + p`` lie in the closed disc of radius r iff (Jury)
    ``p <= r²``, ``r² − s r + p >= 0`` and ``r² + s r + p >= 0``. The next ``q`` modes, simple
    there, get one modulus constraint each. Returns ``(g, dg/dK)``.
    """
    from scipy.linalg import schur

    Acl = loop.closed_loop(K)
    eigs = _eig(Acl)
    lam = eigs[0]
    mods = np.sort(np.abs(lam))[::-1]
    top = lam[np.argmax(np.abs(lam))]
    # cluster: a complex pair, two leading reals, or a lone leading real
    if abs(top.imag) > 1e-12 or (mods.size > 1 and _next_is_real(lam, top)):
        k = 2
    else:
        k = 1
    thresh = 0.5 * (mods[k - 1] + mods[k]) if mods.size > k else 0.0
    T, Z, sdim = schur(Acl, output="real", sort=lambda re, im: np.hypot(re, im) > thresh)
    if sdim != k:  # a tie with the next mode: fall back to the plain modulus of the leading mode
        k = 1
        T, Z, sdim = schur(Acl, output="real", sort=lambda re, im: np.hypot(re, im) >= mods[0] * (1 - 1e-9))
        k = sdim
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    Y = _sylvester_quasi_triangular(T11, T22, T12) if T22.size else np.zeros((k, 0))
    Wt = np.hstack([np.eye(k), Y]) @ Z.T  # left invariant basis, Wt @ V = I
    V = Z[:, :k]
    a = Wt @ loop.Bu
    B = loop.S @ V  # row j: S_j V
    p_gain = loop.S.shape[0]
    if k == 2:
        s, pr = np.trace(T11), np.linalg.det(T11)
        adj = np.array([[T11[1, 1], -T11[0, 1]], [-T11[1, 0], T11[0, 0]]])
        ds = -(B @ a)
        dp = -np.einsum("jk,kl,l->j", B, adj, a)
    else:
        lam1 = T11[0, 0]
        s, pr = 2.0 * lam1, lam1**2
        dl = -(B[:, 0] * a[0])
        ds, dp = 2.0 * dl, 2.0 * lam1 * dl
    r = rmax
    g = [pr - r * r, -(r * r - s * r + pr), -(r * r + s * r + pr)]
    dg = [dp, -(-ds * r + dp), -(ds * r + dp)]
    # remaining modes (outside the cluster), one modulus constraint each
    vals, grads = _leading_modes(loop, eigs, q + 2)
    n_cluster_modes = 1  # the cluster is one entry of leading_modes (a pair or one real) ...
    if k == 2 and abs(top.imag) <= 1e-12:
        n_cluster_modes = 2  # ... or two real modes
    g += list(vals[n_cluster_modes : n_cluster_modes + q] - r * r)
    dg += list(grads[n_cluster_modes : n_cluster_modes + q])
    g = np.asarray(g)
    dg = np.asarray(dg).reshape(len(g), p_gain)
    return g, dg


def _sylvester_quasi_triangular(T11, T22, T12):
    """``Y`` with ``T11 Y - Y T22 = T12`` for blocks of a real Schur form (LAPACK trsyl, no
    re-factorisation: both are already quasi-triangular)."""
    from scipy.linalg import lapack

    Y, scale, info = lapack.dtrsyl(T11, T22, T12, isgn=-1)
    if info < 0:
        raise np.linalg.LinAlgError(f"trsyl failed (info {info})")
    return Y / scale


def _next_is_real(lam: np.ndarray, top: complex) -> bool:
    rest = list(lam)
    rest.remove(top)
    return abs(max(rest, key=abs).imag) <= 1e-12


class DiscBlock:
    """:func:`disc_constraints` as a constraint block (``g <= 0``) of
    :class:`servosynth.synthesis.nlp.GainNLP`.

    By default the rows enter IPOPT's Newton model without their curvature: measured on the three
    bundled delayed-output examples (bound active on the DC motor and the two-mass drive), adding
    it by differences of the exact Jacobian (``curvature=True``) took 2-5 times as long and saved
    no iterations.
    """

    def __init__(
        self, loop: AugmentedLoop, rmax: float, q: int, name: str = "spectral_radius", curvature: bool = False
    ):
        self.loop, self.rmax, self.q, self.name = loop, float(rmax), q, name
        if curvature:
            self.row_hessians = self._row_hessians
        self.size = 3 + q
        self.lower = np.full(self.size, -np.inf)
        self.upper = np.zeros(self.size)
        self._key, self._val = None, None

    def _at(self, K):
        K = np.asarray(K, float)
        key = K.tobytes()
        if key != self._key:
            self._key, self._val = key, disc_constraints(self.loop, K, self.rmax, self.q)
        return self._val

    def value(self, K):
        return self._at(K)[0]

    def jacobian(self, K):
        return self._at(K)[1]

    def _row_hessians(self, K):
        return fd_row_hessians(lambda k: disc_constraints(self.loop, k, self.rmax, self.q)[1], K)

    def hessian(self, K, lam):
        p = np.asarray(K).size
        if not hasattr(self, "row_hessians"):
            return np.zeros((p, p))
        return np.einsum("i,ijk->jk", lam, self.row_hessians(K))
