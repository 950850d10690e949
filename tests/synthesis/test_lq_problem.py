"""Delayed-output LQ synthesis (Kim, section III): exact cost, IPOPT vs scipy, degeneracy, bounds."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.optimize import minimize

from servosynth.plants import LinearPlant, kim_flexible_joint
from servosynth.plants.linear import rest_state
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure, augment
from servosynth.synthesis.lq_problem import DelayedOutputProblem
from servosynth.synthesis.spectral_radius import default_max_spectral_radius, disc_constraints

EXAMPLE = yaml.safe_load((Path(__file__).parents[2] / "examples" / "kim_flexible_joint.yaml").read_text())
PAPER_GAINS = EXAMPLE["paper"]["gains"]
T = EXAMPLE["sample_time"]
STRUCT = DelayedOutputStructure(
    T, EXAMPLE["method"]["h"], EXAMPLE["method"]["n_delays"], EXAMPLE["method"]["integrators"]
)
Q = np.diag(EXAMPLE["method"]["Q"])
K_PAPER = np.array([PAPER_GAINS[k] for k in STRUCT.gain_names])
RMAX = default_max_spectral_radius(T, EXAMPLE["requirements"]["settling_time"])[0]


def _problem(ic):
    return DelayedOutputProblem(kim_flexible_joint(), STRUCT, Q, 1.0, ic, RMAX)


def test_controller_state_machine_equals_augmented_loop():
    plant = kim_flexible_joint()
    Phi, Gamma = plant.discretize(T)
    loop = augment(Phi, Gamma, plant.C, STRUCT)
    y_loop = loop.step_response(K_PAPER, 300)
    c = DelayedOutputController(STRUCT, K_PAPER)
    st, x, ys = c.initial_state(0.0), np.zeros(4), []
    for _ in range(300):
        y = (plant.C @ x)[0]
        ys.append(y)
        u, st = c.step(st, y, 1.0)
        x = Phi @ x + Gamma.ravel() * u
    assert np.max(np.abs(np.array(ys) - y_loop)) < 1e-12


@pytest.mark.parametrize("ic", ["literal", "relaxed"])
def test_lyapunov_cost_equals_the_sum_of_eq8(ic):
    prob = _problem(ic)
    loop = prob.loop
    Acl = loop.closed_loop(K_PAPER)
    z = prob.z0()
    Wx = loop.E.T @ Q @ loop.E
    J = 0.0
    for _ in range(4000):  # |λ|^4000 < 1e-90
        u = -K_PAPER @ loop.S @ z
        J += z @ Wx @ z + u * u
        z = Acl @ z
    assert prob.cost(K_PAPER) == pytest.approx(J, rel=1e-10)


def test_relaxed_initial_condition_relaxes_the_spring():
    plant = kim_flexible_joint()
    x = rest_state(plant, 1.0)
    assert x[0] == pytest.approx(1.0)
    assert x[2] == pytest.approx(1.0 / 4.8)  # x3 = x1/Kp: motor angle consistent with the load
    assert np.allclose(plant.A @ x, 0.0, atol=1e-12)


def test_default_spectral_radius_bound_follows_settling_time():
    r, why = default_max_spectral_radius(0.05, 5.0)
    tau = -0.05 / np.log(r)
    assert 4 * tau == pytest.approx(5.0)
    assert "settling" in why


@pytest.fixture(scope="module")
def relaxed_result():
    return _problem("relaxed").solve(n_starts=2, seed=1)


def test_ipopt_converges_and_scipy_lands_on_the_same_cost(relaxed_result):
    r = relaxed_result
    assert r.success and r.status == "Solve_Succeeded"
    assert r.spectral_radius < RMAX and not r.constraint_active
    assert r.gradient_norm < 1e-6 * r.cost
    prob = _problem("relaxed")
    s = minimize(prob.cost, K_PAPER, method="BFGS", options={"gtol": 1e-9, "maxiter": 2000})
    assert s.fun == pytest.approx(r.cost, rel=1e-6)
    assert prob.cost(r.controller.gains) == pytest.approx(r.cost, rel=1e-12)


def test_paper_gains_are_not_stationary_for_either_reading(relaxed_result):
    # the eq (11) gains cost more than our optimum, and the gradient there is far from zero
    for ic in ("literal", "relaxed"):
        prob = _problem(ic)
        g = np.array(
            [(prob.cost(K_PAPER + 1e-6 * e) - prob.cost(K_PAPER - 1e-6 * e)) / 2e-6 for e in np.eye(6)]
        )
        assert np.linalg.norm(g) > 1.0
    assert _problem("relaxed").cost(K_PAPER) > relaxed_result.cost


def test_literal_cost_is_degenerate_without_the_bound():
    # unconstrained, the literal cost keeps falling as the loop approaches the unit circle
    prob = _problem("literal")
    with np.errstate(invalid="ignore"):
        s = minimize(prob.cost, K_PAPER, method="BFGS", options={"maxiter": 200})
    rho = prob.loop.spectral_radius(s.x)
    assert rho > 0.99 and s.fun < prob.cost(K_PAPER)
    # an integrator mode the initial condition barely excites: shrinking K5 walks it to z = 1
    k = s.x.copy()
    k[4] *= 0.1
    assert prob.loop.spectral_radius(k) > rho and np.isfinite(prob.cost(k))


def test_disc_constraints_are_exact_and_differentiable():
    loop = _problem("literal").loop
    for K in (K_PAPER, K_PAPER * 0.5):
        g, dg = disc_constraints(loop, K, 0.95, 4)
        rho = loop.spectral_radius(K)
        assert (np.max(g) <= 0) == (rho <= 0.95)

        def g_at(k):
            return disc_constraints(loop, k, 0.95, 4)[0]

        fd = np.array([(g_at(K + 1e-7 * e) - g_at(K - 1e-7 * e)) / 2e-7 for e in np.eye(6)]).T
        assert np.allclose(dg, fd, atol=1e-5)


def test_user_plant_given_by_matrices():
    # a double integrator: one integrator and the current output suffice
    plant = LinearPlant(np.array([[0, 1], [0, 0.0]]), np.array([0, 1.0]), np.array([1, 0.0]))
    st = DelayedOutputStructure(0.1, h=1, n_delays=1, n_integrators=1)
    prob = DelayedOutputProblem(plant, st, np.diag([1.0, 0.0, 1.0]), 1.0, "relaxed", 0.99)
    r = prob.solve(n_starts=2)
    assert r.success and r.spectral_radius < 0.99


def test_unstabilisable_plant_is_detected():
    # the second state is decoupled from u and unstable
    plant = LinearPlant(np.array([[0, 0], [0, 1.0]]), np.array([1.0, 0]), np.array([1, 0.0]))
    st = DelayedOutputStructure(0.1, h=1, n_delays=1, n_integrators=1)
    ok, bad = DelayedOutputProblem(plant, st, np.eye(3), 1.0, "literal", 0.99).is_stabilizable()
    assert not ok and any(abs(z) > 1 for z in bad)


def _linear_example(name):
    """Problem of a bundled linear-plant example, built without the app layer."""
    d = yaml.safe_load((Path(__file__).parents[2] / "examples" / f"{name}.yaml").read_text())
    p, m = d["plant"], d["method"]
    plant = LinearPlant(np.array(p["A"]), np.array(p["B"]), np.array(p["C"]))
    st = DelayedOutputStructure(d["sample_time"], m["h"], m["n_delays"], m["integrators"])
    rmax = default_max_spectral_radius(d["sample_time"], d["requirements"]["settling_time"])[0]
    return DelayedOutputProblem(plant, st, np.diag(m["Q"]), m["R"], m["initial_condition"], rmax)


@pytest.mark.parametrize("name", ["dc_motor_servo", "two_mass_drive"])
def test_badly_scaled_user_plants_synthesise_to_a_certified_optimum(name):
    # gains of order 1e2-1e3 with finite-difference cancellations; starts come from the plant
    prob = _linear_example(name)
    r = prob.solve(n_starts=2)
    assert r.status == "Solve_Succeeded" and r.success and r.n_converged == 2
    assert r.spectral_radius <= prob.max_spectral_radius * (1 + 1e-6)
    assert r.lagrangian_gradient_norm < 1e-6 * r.cost
    costs = [s["cost"] for s in r.starts]
    assert max(costs) == pytest.approx(min(costs), rel=1e-8)  # both starts agree


def test_start_search_goes_below_the_radius_a_random_search_found():
    # Nelder-Mead from large random starts reached 0.9885 on the two-mass drive
    from servosynth.synthesis.starts import reach_spectral_radius

    loop = _linear_example("two_mass_drive").loop
    K, radii = reach_spectral_radius(loop, 0.9885)
    assert loop.spectral_radius(K) < 0.9885 and radii[0] >= 1.0 - 1e-9


def test_failed_start_search_reports_what_it_reached_not_a_proof():
    from servosynth.synthesis.starts import NoStabilizingGains

    # a double integrator fed back through y(k) and one integrator only: no derivative action
    plant = LinearPlant(np.array([[0, 1], [0, 0.0]]), np.array([0, 1.0]), np.array([1, 0.0]))
    st = DelayedOutputStructure(0.1, h=1, n_delays=0, n_integrators=1)
    prob = DelayedOutputProblem(plant, st, np.diag([1.0, 0.0, 1.0]), 1.0, "relaxed", 0.99)
    with pytest.raises(NoStabilizingGains) as info:
        prob.solve(n_starts=1)
    e = info.value
    msg = str(e)
    assert msg.startswith("found no gains with spectral radius below 0.99; best reached")
    assert "not a proof" in msg and "n_delays" in msg
    assert e.best_radius >= 0.99 and prob.loop.spectral_radius(e.best_gains) == pytest.approx(e.best_radius)
    assert isinstance(e, ValueError)  # the app layer's existing handler reports it as a design failure
