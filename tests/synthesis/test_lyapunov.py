"""Stein solves and the exact derivatives of the Lyapunov cost against scipy and finite differences."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.linalg import solve_discrete_lyapunov

from servosynth.plants import kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputStructure
from servosynth.synthesis.lq_problem import DelayedOutputProblem
from servosynth.synthesis.lyapunov import QuadraticCost, SteinSolver

EXAMPLE = yaml.safe_load((Path(__file__).parents[2] / "examples" / "kim_flexible_joint.yaml").read_text())
STRUCT = DelayedOutputStructure(EXAMPLE["sample_time"], 2, 3, 2)
K_PAPER = np.array([EXAMPLE["paper"]["gains"][k] for k in STRUCT.gain_names])


def _problem():
    return DelayedOutputProblem(kim_flexible_joint(), STRUCT, np.diag(EXAMPLE["method"]["Q"]), 1.0, "relaxed")


def test_stein_solver_matches_scipy_for_both_equations_and_stacks():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(9, 9))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    C = rng.normal(size=(3, 9, 9))
    st = SteinSolver(A)
    X, P = st.solve(C), st.solve_adjoint(C)
    for k in range(3):
        assert np.allclose(X[k], solve_discrete_lyapunov(A, C[k]), rtol=1e-10, atol=1e-10)
        assert np.allclose(P[k], solve_discrete_lyapunov(A.T, C[k]), rtol=1e-10, atol=1e-10)


def test_cost_equals_scipy_lyapunov():
    prob = _problem()
    loop, z0 = prob.loop, prob.z0()
    KS = K_PAPER @ loop.S
    P = solve_discrete_lyapunov(loop.closed_loop(K_PAPER).T, prob.weights(loop) + np.outer(KS, KS))
    assert prob.cost(K_PAPER) == pytest.approx(z0 @ P @ z0, rel=1e-12)


@pytest.mark.parametrize("alpha", [1.0, 0.97])
def test_gradient_and_hessian_are_exact(alpha):
    prob = _problem()
    loop, z0 = prob.loop, prob.z0()
    qc = QuadraticCost(loop.A0, loop.Bu, loop.S, prob.weights(loop), 1.0, np.outer(z0, z0), alpha)
    J, g, H = qc.derivatives(K_PAPER)
    h = 1e-5
    E = np.eye(K_PAPER.size) * h
    g_fd = np.array([(qc.value(K_PAPER + e) - qc.value(K_PAPER - e)) / (2 * h) for e in E])
    H_fd = np.array([(qc.at(K_PAPER + e).gradient - qc.at(K_PAPER - e).gradient) / (2 * h) for e in E])
    assert np.allclose(g, g_fd, rtol=1e-6, atol=1e-6 * np.abs(g).max())
    assert np.allclose(H, H_fd, rtol=1e-6, atol=1e-6 * np.abs(H).max())
    assert np.allclose(H, H.T)


def test_scaled_cost_is_a_barrier_on_the_spectral_radius():
    loop = _problem().loop
    rho = loop.spectral_radius(K_PAPER)
    for alpha, finite in ((rho * 1.001, True), (rho * 0.999, False)):
        qc = QuadraticCost(loop.A0, loop.Bu, loop.S, np.eye(12), 1.0, np.eye(12), alpha)
        assert np.isfinite(qc.value(K_PAPER)) == finite
