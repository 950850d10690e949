"""The structured every-crossing search (low-rank reduction) against the dense generalised eigenproblem."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from servosynth.plants.kang_scara import KangScara, surrogate_parasitics
from servosynth.synthesis.robust_deterministic import (
    F_tilde,
    design,
    frozen_forms,
    full_loop,
    linear_mu_star,
    stable_intervals,
)

PAPER = yaml.safe_load((Path(__file__).parents[2] / "examples" / "kang_scara.yaml").read_text())["paper"]


def _same(a, b, rel=1e-9):
    assert len(a) == len(b), (a, b)
    for (a0, a1), (b0, b1) in zip(a, b, strict=True):
        for x, y in ((a0, b0), (a1, b1)):
            assert x == y or abs(x - y) <= rel * max(abs(x), abs(y)), (a, b)


@pytest.mark.slow
@pytest.mark.parametrize(
    "pattern, configs, linearised",
    [("butterworth", [(0.0, 0.0), (np.pi / 2, 6.81)], (False, True)), ("repeated", [(0.0, 0.0)], (True,))],
)
def test_kang_loops_structured_equals_dense(pattern, configs, linearised):
    robot = KangScara(parasitics=surrogate_parasitics(pattern=pattern))
    p = PAPER["continuous_design"]
    d = design(robot, p["Q"], p["gamma0"], p["gamma1"], p["epsilon"], p["rho"], lmi=False)
    for t2, m in configs:
        ((*_, spf),) = frozen_forms(robot, [t2], [m])
        for lin in linearised:
            gain = d.linearised_gain if lin else d.gamma1
            As, Af = full_loop(spf, d.Kbar, gain)
            fast = stable_intervals(As, Af)
            _same(fast, stable_intervals(As, Af, crossings="dense"))
            # μ* = 1/(start of the last interval): stable just below, unstable just above
            mu = linear_mu_star(spf, d.Kbar, gain)
            assert mu == pytest.approx(1.0 / fast[-1][0], rel=1e-15)
            for k, stable in ((0.999, True), (1.001, False)):
                assert (np.linalg.eigvals(As + Af / (k * mu)).real.max() < 0) == stable
    Fz = F_tilde(spf, d.Kbar, 0.0)
    F1 = F_tilde(spf, d.Kbar, 1.0) - Fz
    _same(stable_intervals(Fz, F1), stable_intervals(Fz, F1, crossings="dense"))


def test_several_intervals_and_both_rank_orders():
    # block-diagonal family: A_a(p) Hurwitz iff 1 < p < 3 (real crossing at 1, pair at ±j√2 at 3), A_c(p)
    # iff p > 2 (pair at ±j), so A(p) = diag(A_a, A_c) iff 2 < p < 3; A1 has rank 3 of 4
    Aa0, Aa1 = np.array([[0.0, 1.0], [1.0, -3.0]]), np.array([[0.0, 0.0], [-1.0, 1.0]])
    Ac0, Ac1 = np.array([[0.0, 1.0], [-1.0, 2.0]]), np.array([[0.0, 0.0], [0.0, -1.0]])
    A0 = np.block([[Aa0, np.zeros((2, 2))], [np.zeros((2, 2)), Ac0]])
    A1 = np.block([[Aa1, np.zeros((2, 2))], [np.zeros((2, 2)), Ac1]])
    for lo in (0.0, -5.0):
        (iv,) = stable_intervals(A0, A1, lo, np.inf)
        assert iv == pytest.approx((2.0, 3.0), rel=1e-12)
    # a random dense family with two stable intervals
    rng = np.random.default_rng(0)
    for _ in range(200):
        A0, A1 = rng.standard_normal((4, 4)), rng.standard_normal((4, 4))
        ref = stable_intervals(A0, A1, -10.0, 10.0, crossings="dense")
        if len(ref) >= 2:
            break
    assert len(ref) == 2
    _same(stable_intervals(A0, A1, -10.0, 10.0), ref)
    # a random rank-2 direction on a random stable matrix (A1 low rank) and its swap (A0 low rank)
    for _ in range(3):
        n = 7
        X = rng.standard_normal((n, n))
        B = X - (np.max(np.linalg.eigvals(X).real) + 0.5) * np.eye(n)
        L = rng.standard_normal((n, 2)) @ rng.standard_normal((2, n))
        _same(stable_intervals(B, L, -50.0, 50.0), stable_intervals(B, L, -50.0, 50.0, crossings="dense"))
        _same(stable_intervals(L, B, 0.0, np.inf), stable_intervals(L, B, 0.0, np.inf, crossings="dense"))
