"""Parasitic SISO blocks as well-conditioned real state space, one bank of blocks per signal path.

A block (actuator, position or velocity sensor of one joint) is re-realised from its poles and zeros as
a cascade of first- and second-order sections with states scaled to O(input): companion forms of stiff
high-order blocks are ill-conditioned and make implicit steppers crawl. :class:`BlockBank` stacks the
blocks of all joints block-diagonally.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal

__all__ = ["BlockBank", "block_bank", "siso_state_space"]


def _char_omega(eigs) -> float:
    mag = np.abs(np.asarray(eigs))
    mag = mag[mag > 0]
    return float(np.exp(np.mean(np.log(mag)))) if mag.size else 1.0


def _split_roots(r):
    """Complex roots (upper half-plane representatives, by magnitude) and real roots (by magnitude)."""
    r = np.asarray(r, complex).ravel()
    is_real = np.abs(r.imag) <= 1e-9 * np.maximum(1.0, np.abs(r))
    cplx = sorted(r[~is_real & (r.imag > 0)], key=abs)
    real = sorted(r[is_real].real, key=abs)
    return list(cplx), list(real)


def _section(poles, zeros):
    """One real section ``prod(s - zeros) / prod(s - poles)`` (order 1 or 2) with a normal or
    triangular ``A`` (companion forms of stiff blocks spoil Radau's error estimate), ``C`` and ``D``
    fitted to the numerator, states scaled uniformly to O(input)."""
    if len(poles) == 1:
        A, B = np.array([[poles[0].real]]), np.array([[1.0]])
    else:
        # [[sigma, r], [-w^2/r, sigma]] tends to a controllable Jordan block as w -> 0, so nearly
        # repeated real poles (a polynomial's triple root splits by ~eps^(1/3)) stay well conditioned
        p1, p2 = complex(poles[0]), complex(poles[1])
        r = float(np.sqrt(abs(p1 * p2))) or 1.0
        if abs(p1.imag) > 0:
            A = np.array([[p1.real, r], [-(p1.imag**2) / r, p1.real]])
        else:
            A = np.array([[p1.real, r], [0.0, p2.real]])
        B = np.array([[0.0], [1.0]])
    k = A.shape[0]
    den = np.real(np.poly(np.linalg.eigvals(A)))
    num = np.real(np.poly(zeros)) if len(zeros) else np.array([1.0])
    wn = _char_omega(np.linalg.eigvals(A))
    n0, d0 = np.polyval(num, 0.0), np.polyval(den, 0.0)
    if abs(n0) > 1e-9 * np.max(np.abs(num)) * max(1.0, wn) ** len(zeros) and d0 != 0.0:
        num = num * (d0 / n0)
    else:
        num = num / abs(np.polyval(num, 1j * wn) / np.polyval(den, 1j * wn))
    num = np.concatenate([np.zeros(k + 1 - num.size), num])
    D = num[0] / den[0]
    rem = num - D * den
    # C (sI - A)^{-1} B = rem(s) / den(s): linear in C, fitted at k points on the circle |s| = wn
    pts = wn * np.exp(1j * np.linspace(0.3, 2.8, k))
    G = np.array([np.linalg.solve(s * np.eye(k) - A, B).ravel() for s in pts])
    rhs = np.array([np.polyval(rem, s) / np.polyval(den, s) for s in pts])
    C = np.linalg.lstsq(np.vstack([G.real, G.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    g = np.max(np.abs(np.linalg.solve(1j * wn * np.eye(k) - A, B)))
    return A, B / g, C.reshape(1, k) * g, float(D)


def _cascade_from_zpk(z, p, k):
    """Real state space of ``k prod(s - z) / prod(s - p)`` as a series of first- and second-order
    sections: a companion form of a 10th-order sensor with 1e4 rad/s poles has coefficients near
    1e40, and even a well-scaled one makes Radau crawl."""
    pc, pr = _split_roots(p)
    zc, zr = _split_roots(z)
    if len(z) > len(p):
        raise ValueError("improper transfer function (more zeros than poles)")
    secs = [[[c, np.conj(c)], []] for c in pc]
    for s in secs:
        if zc:
            c = zc.pop(0)
            s[1] = [c, np.conj(c)]
    while zc:  # complex zeros left over: put them on a pair of real poles
        c = zc.pop(0)
        secs.append([[pr.pop(0), pr.pop(0)], [c, np.conj(c)]])
    secs += [[[r], []] for r in pr]
    for s in secs:
        while len(s[1]) < len(s[0]) and zr:
            s[1].append(zr.pop(0))
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = 1.0
    for poles, zeros in secs:
        a, b, c, d = _section(poles, zeros)
        na = A.shape[0]
        A = np.block([[A, np.zeros((na, a.shape[0]))], [b @ C, a]])
        B = np.vstack([B, b * D])
        C = np.hstack([d * C, c])
        D = d * D
    # overall gain: match k prod(s - z)/prod(s - p) at one frequency
    w0 = _char_omega(p) if len(p) else 1.0
    s0 = 1j * w0 * 0.37
    want = k * np.prod(s0 - np.asarray(z, complex)) / np.prod(s0 - np.asarray(p, complex))
    have = (C @ np.linalg.solve(s0 * np.eye(A.shape[0]) - A, B)).item() + D if A.size else D
    ratio = np.real(want / have)
    return A, B, C * ratio, D * ratio


def _ss_to_zpk(A, B, C, D):
    """Poles, transmission zeros (finite generalised eigenvalues) and gain of a SISO state space."""
    n = A.shape[0]
    p = np.linalg.eigvals(A) if n else np.zeros(0)
    if n == 0:
        return np.zeros(0), p, float(D.item())
    M = np.block([[A, B], [C, D]])
    N = np.zeros((n + 1, n + 1))
    N[:n, :n] = np.eye(n)
    ev = linalg.eigvals(M, N)
    z = ev[np.isfinite(ev) & (np.abs(ev) < 1e12 * max(1.0, np.max(np.abs(p))))]
    s0 = 0.37j * _char_omega(p)
    g = (C @ np.linalg.solve(s0 * np.eye(n) - A, B)).item() + D.item()
    k = np.real(g * np.prod(s0 - p) / np.prod(s0 - z))
    return z, p, float(k)


def siso_state_space(block, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Continuous SISO block as ``(A, B, C, D)`` with ``B`` of shape ``(n, 1)``, ``C`` ``(1, n)``.

    Every block is re-realised from its poles and zeros as a cascade of first/second-order sections
    with states scaled to O(input): companion forms of stiff high-order blocks are ill-conditioned and
    make Radau crawl. Only the input/output behaviour is kept (the simulator starts these states in
    steady state).

    Parameters
    ----------
    block : None, tuple or python-control system
        ``None`` (unit gain, no states), ``(A, B, C, D)``, ``(num, den)`` polynomial coefficients
        (highest power first), ``(zeros, poles, gain)``, or a python-control ``StateSpace`` or
        ``TransferFunction``; continuous-time and asymptotically stable.
    scale : float
        Multiplies every time constant: ``G(s) -> G(scale * s)``, i.e. ``A/scale, B/scale``.

    Returns
    -------
    A, B, C : ndarray
        The realisation.
    D : float
        Its feed-through.
    """
    if scale <= 0:
        raise ValueError("parasitic_scale must be > 0")
    if block is None:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0
    if hasattr(block, "A") and hasattr(block, "B"):
        _check_continuous(block)
        block = (block.A, block.B, block.C, block.D)
    elif hasattr(block, "num") and hasattr(block, "den"):
        _check_continuous(block)
        block = (block.num[0][0], block.den[0][0])
    if len(block) == 4:
        A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in block)
        n = A.shape[0] if A.size else 0
        zpk = _ss_to_zpk(A.reshape(n, n), B.reshape(n, 1), C.reshape(1, n), D.reshape(1, 1))
    elif len(block) == 3:
        zpk = (
            np.atleast_1d(np.asarray(block[0], complex)),
            np.atleast_1d(np.asarray(block[1], complex)),
            float(block[2]),
        )
    elif len(block) == 2:
        num, den = (np.atleast_1d(np.squeeze(np.asarray(x, float))) for x in block)
        zpk = signal.tf2zpk(num, den)
    else:
        raise TypeError(f"cannot interpret {block!r} as a SISO LTI block")
    A, B, C, D = _cascade_from_zpk(*zpk)
    if A.size and np.max(np.linalg.eigvals(A).real) >= 0:
        raise ValueError("parasitic blocks must be asymptotically stable")
    return A / scale, B / scale, C, float(D)


def _check_continuous(sys):
    dt = getattr(sys, "dt", 0)
    if dt not in (0, None):
        raise ValueError("parasitic blocks must be continuous-time")
    if getattr(sys, "ninputs", 1) != 1 or getattr(sys, "noutputs", 1) != 1:
        raise ValueError("parasitic blocks must be SISO")


@dataclass(frozen=True)
class BlockBank:
    """``n`` SISO blocks stacked block-diagonally: ``dx = A x + B v``, ``y = C x + D * v``.

    Attributes
    ----------
    A, B, C : ndarray
        Shapes ``(N, N)``, ``(N, n)``, ``(n, N)`` for ``N`` states in all and ``n`` joints.
    D : ndarray
        ``(n,)`` feed-through per joint.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def n_states(self) -> int:
        """Number of states of all blocks together."""
        return self.A.shape[0]

    def steady_state(self, v: np.ndarray) -> np.ndarray:
        """States at rest under the constant input ``v`` (zeros if ``A`` is singular)."""
        if self.n_states == 0:
            return np.zeros(0)
        try:
            return np.linalg.solve(self.A, -self.B @ v)
        except np.linalg.LinAlgError:
            return np.zeros(self.n_states)


def block_bank(blocks, n: int, scale: float) -> BlockBank:
    """The bank of one SISO block per joint (``None`` for all unit gains), each re-realised by
    :func:`siso_state_space` with its time constants multiplied by ``scale``."""
    if blocks is None:
        blocks = [None] * n
    if len(blocks) != n:
        raise ValueError(f"need one parasitic block per joint ({n}), got {len(blocks)}")
    ss = [siso_state_space(b, scale) for b in blocks]
    sizes = [a.shape[0] for a, *_ in ss]
    N = sum(sizes)
    A, B, C = np.zeros((N, N)), np.zeros((N, n)), np.zeros((n, N))
    D = np.zeros(n)
    o = 0
    for i, (a, b, c, d) in enumerate(ss):
        k = sizes[i]
        A[o : o + k, o : o + k] = a
        B[o : o + k, i] = b.ravel()
        C[i, o : o + k] = c.ravel()
        D[i] = d
        o += k
    return BlockBank(A, B, C, D)
