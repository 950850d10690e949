"""Requirement-, robustness- and limit-cycle-aware synthesis over plant sets."""

from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import yaml

from servosynth.plants import KimParameters, LinearPlant, kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.synthesis.describing_function import predict_limit_cycles
from servosynth.synthesis.lq_problem import DelayedOutputProblem
from servosynth.synthesis.plant_set_design import DesignConstraints, PlantSet, PlantSetProblem, step_figures
from servosynth.synthesis.plant_set_design.blocks import StepSamples
from servosynth.verification.checks import detect_limit_cycle, step_metrics

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ROBUST = yaml.safe_load((EXAMPLES / "kim_robust.yaml").read_text())


def _structure(d):
    m = d["method"]
    return DelayedOutputStructure(d["sample_time"], m["h"], m["n_delays"], m["integrators"])


def kim_problem(**req_changes) -> PlantSetProblem:
    """examples/kim_robust.yaml as a problem, built without the app layer."""
    m, r = ROBUST["method"], ROBUST["requirements"]
    section = m["plant_set"]
    ps = PlantSet.over_parameter(
        kim_flexible_joint,
        section["parameter"],
        KimParameters().as_dict(),
        scale=tuple(section["scale"]),
        n=section["n"],
    )
    req = DesignConstraints(
        overshoot=r["overshoot"],
        settling_time=r["settling_time"],
        max_limit_cycle_amplitude=m["max_limit_cycle_amplitude"],
        limit_cycle_cut=m["limit_cycle_element"],
    )
    req = replace(req, **req_changes)
    return PlantSetProblem(
        ps, _structure(ROBUST), np.diag(m["Q"]), m["R"], m["initial_condition"], req, m["objective"]
    )


@lru_cache(maxsize=1)
def robust_result():
    return kim_problem().solve(n_starts=1)


def test_plant_set_spans_the_load_range_at_ends_and_interior():
    ps = kim_problem().plant_set
    J = [p["J"] for p in ps.parameters]
    assert len(J) >= 3 and min(J) == pytest.approx(0.15) and max(J) == pytest.approx(0.3)
    assert ps.parameters[ps.nominal]["J"] == pytest.approx(KimParameters().J)
    assert [p.A[1, 2] for p in ps.plants] == pytest.approx([200 / j for j in J])  # Ks/J


@pytest.mark.slow
def test_robust_design_meets_every_requirement_at_every_plant():
    res = robust_result()
    assert res.success and res.status == "Solve_Succeeded" and not res.compromise, res.verdict
    assert res.lagrangian_gradient_norm < 1e-6
    c = DelayedOutputController.from_dict(_structure(ROBUST), res.gains)
    lim = ROBUST["method"]["max_limit_cycle_amplitude"]
    for rep, plant, member in zip(
        res.plants, kim_problem().plant_set.plants, kim_problem().members, strict=True
    ):
        # checked independently: verification's step metrics and a fresh describing-function scan
        y = member.loop.step_response(c.gains, 1200)
        sm = step_metrics(np.arange(1200) * 0.05, y, 1.0)
        assert sm.overshoot <= ROBUST["requirements"]["overshoot"]
        assert sm.settling_time <= ROBUST["requirements"]["settling_time"]
        assert member.loop.spectral_radius(c.gains) <= kim_problem().rmax
        M1 = max(p.M1 for p in predict_limit_cycles(plant, c, cut="motor") if p.stable)
        assert M1 <= lim and M1 == pytest.approx(rep.predicted_limit_cycle["M1"], rel=1e-9)
        assert all(r.passed for r in rep.requirements.values())
    d = res.as_dict()
    assert {"label", "parameters", "requirements", "spectral_radius", "predicted_limit_cycle"} <= set(
        d["plant_set"][0]
    )
    assert d["plant_set"][0]["requirements"]["overshoot"].keys() == {"value", "limit", "pass"}


@pytest.mark.slow
def test_nominal_simulated_limit_cycle_is_below_10_mV():
    from servosynth.verification.references import Step
    from servosynth.verification.sampled import simulate

    res = robust_result()
    c = DelayedOutputController.from_dict(_structure(ROBUST), res.gains)
    v = ROBUST["verification"]
    sol = simulate(kim_flexible_joint(), c, Step(v["step"]), v["t_final"])  # motor and load friction
    lc = detect_limit_cycle(sol.t, sol.y, tail_fraction=0.3)
    assert lc.amplitude < ROBUST["requirements"]["limit_cycle_amplitude"]


def test_worst_case_objective_is_no_worse_than_the_single_plant_optimum_over_the_set():
    rmax = kim_problem().rmax  # exp(-4T/Ts) of the example, kept without the step requirements
    prob = kim_problem(
        overshoot=None, settling_time=None, max_limit_cycle_amplitude=None, max_spectral_radius=rmax
    )
    nominal = prob.members[prob.plant_set.nominal]
    single = nominal.solve(n_starts=1)
    worst_single = max(m.cost(single.controller.gains) for m in prob.members)
    res = prob.solve(n_starts=1)
    assert res.success
    assert res.objective_value <= worst_single * (1 + 1e-9)
    # the nominal plant alone is a relaxation; both are IPOPT optima at its tol 1e-8, so they may tie to
    # that tolerance (they agreed to 2e-14 relative, in either order, on two machines)
    assert res.objective_value >= single.cost * (1 - 1e-8)


def test_conflicting_requirements_are_reported_as_a_search_result_with_the_binding_constraint():
    d = yaml.safe_load((EXAMPLES / "dc_motor_servo.yaml").read_text())
    p, m = d["plant"], d["method"]
    base = LinearPlant(np.array(p["A"]), np.array(p["B"]), np.array(p["C"]))
    ps = PlantSet.single(base)
    # settled within two samples and no overshoot: beyond a 2-delay output feedback
    req = DesignConstraints(overshoot=0.01, settling_time=2 * d["sample_time"], max_spectral_radius=0.96)
    res = PlantSetProblem(ps, _structure(d), np.diag(m["Q"]), m["R"], "relaxed", req).solve(n_starts=1)
    assert not res.success and not res.feasible and res.compromise
    assert res.verdict.startswith("found no gains meeting every requirement")
    assert "not a proof" in res.verdict
    failing = {k for p in res.plants for k, r in p.requirements.items() if not r.passed}
    assert failing and failing <= {b.requirement for b in res.binding}


@pytest.mark.slow
def test_linear_plant_set_of_inertia_variants():
    # the DC-motor servo at 0.7 and 1.3 times its inertia, given as A, B variants
    d = yaml.safe_load((EXAMPLES / "dc_motor_servo.yaml").read_text())
    p, m = d["plant"], d["method"]
    base = LinearPlant(np.array(p["A"]), np.array(p["B"]), np.array(p["C"]))

    def variant(s):  # J omega' = -(b + Kt Kb / R) omega + Kt / R u, J = s * 1e-4
        return {
            "A": [[0, 1], [0, -(1e-5 + 0.05**2 / 2) / (s * 1e-4)]],
            "B": [0, 0.05 / (2 * s * 1e-4)],
        }

    ps = PlantSet.from_variants(base, [variant(0.7), variant(1.3)], labels=["J x 0.7", "J x 1.3"])
    assert ps.labels == ("nominal", "J x 0.7", "J x 1.3")
    req = DesignConstraints(
        overshoot=d["requirements"]["overshoot"], settling_time=d["requirements"]["settling_time"]
    )
    prob = PlantSetProblem(ps, _structure(d), np.diag(m["Q"]), m["R"], "relaxed", req, "worst")
    res = prob.solve(n_starts=1)
    assert res.success, res.verdict
    for rep in res.plants:
        assert rep.requirements["settling_time"].value <= d["requirements"]["settling_time"]
        assert rep.requirements["overshoot"].value <= d["requirements"]["overshoot"]
    # the nominal single-plant LQ optimum misses the settling time this design meets
    single = DelayedOutputProblem(base, _structure(d), np.diag(m["Q"]), m["R"], "relaxed", prob.rmax).solve(
        n_starts=1
    )
    y = prob.members[0].loop.step_response(single.controller.gains, 2000)
    assert step_figures(y, d["sample_time"], 0.02)[1] > d["requirements"]["settling_time"]
    mean = PlantSetProblem(ps, _structure(d), np.diag(m["Q"]), m["R"], "relaxed", req, "mean").solve(
        n_starts=1
    )
    assert mean.success and mean.objective_value <= np.mean([r.cost for r in res.plants]) * (1 + 1e-9)


def test_step_response_derivatives_equal_casadi_ad():
    loop = kim_problem().members[0].loop
    n, p = 200, loop.S.shape[0]
    K0 = np.array([2.83, 1.21, -0.045, 0.27, 8.84, 8.67])
    Ks, zs = ca.SX.sym("K", p), ca.SX.sym("z", loop.A0.shape[0])
    Acl = ca.DM(loop.A0) - ca.mtimes(ca.DM(loop.Bu), ca.mtimes(Ks.T, ca.DM(loop.S)))
    step = ca.Function("step", [zs, Ks], [ca.mtimes(Acl, zs) + ca.DM(loop.Br)])
    K = ca.MX.sym("K", p)
    y = ca.mtimes(
        ca.DM(loop.C).T, step.mapaccum("acc", n)(ca.MX.zeros(loop.A0.shape[0]), ca.repmat(K, 1, n))
    ).T
    lam = np.random.default_rng(1).normal(size=n)
    sr = StepSamples(loop, n)
    assert np.allclose(sr.value(K0), loop.step_response(K0, n + 1)[1:], atol=1e-13)
    assert np.allclose(
        sr.jacobian(K0), np.asarray(ca.Function("j", [K], [ca.jacobian(y, K)])(K0)), atol=1e-12
    )
    H = np.asarray(ca.Function("h", [K], [ca.hessian(ca.dot(ca.DM(lam), y), K)[0]])(K0))
    assert np.allclose(sr.hessian(K0, lam), H, atol=1e-12 * np.abs(H).max())


def test_step_figures_match_verification_step_metrics():
    loop = kim_problem().members[0].loop
    K = np.array([2.83, 1.21, -0.045, 0.27, 8.84, 8.67])
    y = loop.step_response(K, 800)
    sm = step_metrics(np.arange(800) * 0.05, y, 1.0)
    os_, ts = step_figures(y, 0.05, 0.02)
    assert os_ == pytest.approx(sm.overshoot, abs=1e-12) and ts == pytest.approx(sm.settling_time, abs=1e-12)


@pytest.mark.slow
def test_pareto_front_trades_cost_for_limit_cycle():
    front = kim_problem().pareto(3)
    pts = front.points
    assert len(pts) == 3 and all(p.result.success for p in pts)
    M1 = [p.worst_M1 for p in pts]
    cost = [p.objective_value for p in pts]
    assert M1 == sorted(M1, reverse=True) and cost == sorted(cost)
    assert pts[0].M1_bound is None  # the cost-optimal end, no limit-cycle bound
    assert pts[-1].worst_M1 < ROBUST["method"]["max_limit_cycle_amplitude"] < pts[0].worst_M1


def test_plant_set_constructors_say_what_is_wrong():
    base, params = kim_flexible_joint(), KimParameters().as_dict()
    with pytest.raises(ValueError, match="'Jx' is not a parameter of this plant"):
        PlantSet.over_parameter(kim_flexible_joint, "Jx", params, scale=(0.5, 1))
    with pytest.raises(ValueError, match="exactly one of values, scale, bounds"):
        PlantSet.over_parameter(kim_flexible_joint, "J", params)
    with pytest.raises(ValueError, match="exactly one of values, scale, bounds"):
        PlantSet.over_parameter(kim_flexible_joint, "J", params, values=[0.2], bounds=(0.1, 0.3))
    with pytest.raises(ValueError, match="J values must be positive"):
        PlantSet.over_parameter(kim_flexible_joint, "J", params, values=[0.2, -0.1])
    with pytest.raises(ValueError, match="n >= 2"):
        PlantSet.over_parameter(kim_flexible_joint, "J", params, bounds=(0.1, 0.3), n=1)
    with pytest.raises(ValueError, match=r"variants\[0\]: only A, B, C can vary, got \['D'\]"):
        PlantSet.from_variants(base, [{"D": 1}])
    with pytest.raises(ValueError, match="2 labels for 1 variants"):
        PlantSet.from_variants(base, [{"B": base.B}], labels=["a", "b"])


def test_plant_set_over_values_and_bounds_names_the_nominal():
    params = KimParameters().as_dict()
    by_values = PlantSet.over_parameter(
        kim_flexible_joint, "J", params, values=[0.2, 0.31, 0.4], unit="kg m2"
    )
    assert by_values.nominal == 1 and by_values.labels[1] == "J = 0.31 kg m2 (1.03 x nominal)"
    by_bounds = PlantSet.over_parameter(kim_flexible_joint, "J", params, bounds=(0.15, 0.3), n=4)
    assert [p["J"] for p in by_bounds.parameters] == pytest.approx([0.15, 0.2, 0.25, 0.3])
    assert by_bounds.nominal == 3
    variants = PlantSet.from_variants(kim_flexible_joint(), [{}, {}], labels=[None, "b"], include_base=False)
    assert variants.labels == ("variant 1", "b") and variants.parameters[1] == {"variant": 1, "changed": []}


@pytest.mark.slow
def test_margins_at_the_plant_input_are_met_through_the_sensitivity_peak_they_imply():
    d = yaml.safe_load((EXAMPLES / "dc_motor_servo.yaml").read_text())
    p, m = d["plant"], d["method"]
    base = LinearPlant(np.array(p["A"]), np.array(p["B"]), np.array(p["C"]))
    req = DesignConstraints(
        overshoot=0.1, settling_time=0.5, min_gain_margin_db=10.0, min_phase_margin_deg=50.0
    )
    assert req.sensitivity_bound() == pytest.approx(1 / (2 * np.sin(np.radians(25))))  # PM is the tighter
    prob = PlantSetProblem(
        PlantSet.single(base),
        _structure(d),
        np.diag(m["Q"]),
        m["R"],
        "relaxed",
        req,
    )
    res = prob.solve(n_starts=1)
    assert res.success, res.verdict
    mg = res.plants[0].margins
    assert mg["gain_margin_db"] >= 10.0 and mg["phase_margin_deg"] >= 50.0
    assert mg["sensitivity_peak"] <= req.sensitivity_bound() * (1 + 1e-3)  # grid rows vs exact peak
    assert res.plants[0].requirements["min_phase_margin_deg"].kind == "min"
