"""Matrix exponentials and Taylor series of the mode generators, for one matrix or a stack of them."""

from __future__ import annotations

import numpy as np


def expm_small(A: np.ndarray) -> np.ndarray:
    """``exp(A)`` for small dense matrices by scaling and squaring of a degree-18 Taylor series.

    Pure numpy: scipy's Pade code calls LAPACK, whose threading costs milliseconds on 9x9 matrices
    when cores are shared. Truncation error below ``1e-20 ||A||`` before squaring.
    """
    nrm = float(np.max(np.sum(np.abs(A), axis=0))) if A.size else 0.0
    s = max(0, int(np.ceil(np.log2(nrm / 0.25)))) if nrm > 0.25 else 0
    X = A / (2.0**s)
    n = A.shape[0]
    eye = np.eye(n)
    E = eye
    for k in range(18, 0, -1):  # Horner: I + X/1 (I + X/2 (I + ...))
        E = eye + (X @ E) / k
    for _ in range(s):
        E = E @ E
    return E


def taylor_stack(M: np.ndarray, h: float) -> np.ndarray:
    """``[I; M h; (M h)^2/2!; ...]`` down to terms below ``1e-17`` of the largest: for ``s <= h``
    the exact solution is ``z(s) = sum_k (s/h)^k (Mh)^k/k! z`` summed to machine precision."""
    N = M.shape[0]
    terms = [np.eye(N)]
    X = M * h
    peak, small = 1.0, 0
    for k in range(1, 200):
        terms.append(terms[-1] @ X / k)
        a = float(np.abs(terms[-1]).sum(axis=0).max())
        peak = max(peak, a)
        small = small + 1 if a <= 1e-17 * peak else 0
        if small >= 2 or a == 0.0:
            return np.vstack(terms)
    raise RuntimeError("Taylor series did not converge; lower Exact(max_substep=...)")


def expm_batch(A: np.ndarray) -> np.ndarray:
    """:func:`expm_small` of a stack ``A`` (..., n, n): the same
    scaling, degree-18 Taylor series and squarings, matrix by matrix, computed for all at once."""
    shape = A.shape
    n = shape[-1]
    A = A.reshape(-1, n, n)
    nrm = np.abs(A).sum(axis=1).max(axis=1) if A.size else np.zeros(len(A))
    with np.errstate(divide="ignore"):
        s = np.where(nrm > 0.25, np.ceil(np.log2(nrm / 0.25)), 0.0).astype(int)
    s = np.maximum(s, 0)
    X = A / (2.0**s)[:, None, None]
    eye = np.eye(n)
    E = np.broadcast_to(eye, A.shape)
    for k in range(18, 0, -1):
        E = eye + (X @ E) / k
    for j in range(int(s.max()) if s.size else 0):
        sq = s > j
        E[sq] = E[sq] @ E[sq]
    return E.reshape(shape)


def taylor_terms(X: np.ndarray) -> int:
    """How many terms of ``exp(X) = I + X + X^2/2! + ...`` :func:`taylor_stack` sums for the
    hardest matrix of the stack ``X`` (B, n, n) (two terms in a row below ``1e-17`` of the largest)."""
    B, n = X.shape[0], X.shape[1]
    term = np.broadcast_to(np.eye(n), X.shape)
    peak, small = np.ones(B), np.zeros(B, int)
    for k in range(1, 121):
        term = term @ X / k
        a = np.abs(term).sum(axis=1).max(axis=1)
        peak = np.maximum(peak, a)
        small = np.where(a <= 1e-17 * peak, small + 1, 0)
        if np.all((small >= 2) | (a == 0.0)):
            return k + 1
    raise RuntimeError("Taylor series did not converge; lower max_substep")
