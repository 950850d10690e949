"""Nikolić & Milivojević on the coupled robot: the paper's claims, gripper tracking, the app layer."""

import json

import numpy as np
import pytest
import yaml

from servosynth.plants.nikolic import nikolic_robot
from tests.support import EXAMPLES, example

EX_PATH = EXAMPLES / "nikolic_rzryry.yaml"
EX = example("nikolic_rzryry")
PAPER = EX["paper"]
M = EX["method"]
TOL = M["overshoot_tol"]
INF = np.inf

# Step responses of the coupled robot with the paper's gains (check_claims: all joints 1 rad from
# upright and back, saturation on): overshoot (fraction), 2 % settling time (s, on the 0.01 s output
# grid), peak command / M_max. simulate_robot at rtol 1e-6 and 1e-9 agrees to 1e-8 on the overshoots and
# peaks and to the grid step on the settling times. examples/nikolic_rzryry.md prints these tables.
STEPS = {
    (False, "forward", "pid"): (
        [0.1674801, 0.8510331, 0.4042070],
        [7.04, 8.87, 9.18],
        [0.9978397, 0.8440116, 0.9978397],
    ),
    (False, "forward", "pdf"): (
        [0.0, 0.0, 0.0],
        [1.31, 2.86, 1.31],
        [0.4426786, 0.7861768, 0.5640874],
    ),
    (False, "reverse", "pid"): (
        [0.1724708, 1.862869, 0.7329538],
        [7.07, 14.97, INF],
        [0.9978397, 1.0, 1.0],
    ),
    (False, "reverse", "pdf"): (
        [8.310863e-6, 0.03036351, 0.05689163],
        [1.51, 1.80, 1.57],
        [0.6197625, 1.0, 0.8004191],
    ),
    (True, "forward", "pid"): (
        [0.1753357, 0.1743268, 0.2170512],
        [7.00, 7.35, 3.07],
        [0.9978397, 0.8264766, 0.9978397],
    ),
    (True, "forward", "pdf"): (
        [0.0, 0.0, 0.0],
        [1.32, 3.38, 1.40],
        [0.4426613, 0.7861768, 0.5280484],
    ),
    (True, "reverse", "pid"): (
        [0.1685390, 0.2709073, 0.2136904],
        [7.05, 8.18, 3.01],
        [0.9978397, 1.0, 1.0],
    ),
    (True, "reverse", "pdf"): (
        [6.804718e-6, 0.0, 0.002458097],
        [1.51, 3.00, 1.07],
        [0.6199007, 1.0, 0.8034697],
    ),
}


@pytest.mark.parametrize("key", list(STEPS), ids=lambda k: f"{'ff-' if k[0] else ''}{k[1]}-{k[2]}")
def test_coupled_step_responses_with_the_papers_gains(nikolic_claims, key):
    ff, run, kind = key
    r = nikolic_claims(ff)["runs"][run][kind]
    overshoot, settling, peak = STEPS[key]
    assert r["solver_success"]
    assert r["overshoot"] == pytest.approx(overshoot, rel=1e-5, abs=1e-8)
    assert r["settling_time_s"] == pytest.approx(settling, abs=0.011)
    assert r["peak_torque_over_M_max"] == pytest.approx(peak, rel=1e-5)
    assert r["saturated"] == [p >= 1.0 - 1e-9 for p in peak]


def test_the_papers_claims_on_the_coupled_robot(nikolic_claims):
    # PID overshoots, PDF is aperiodic and faster on the forward motion; on the way back gravity
    # drives joints 2 and 3 of the PDF into saturation and overshoot (3.0 %, 5.7 %)
    assert nikolic_claims(False)["claims"] == {
        "pid_overshoots_forward": True,
        "pdf_aperiodic_forward": True,
        "pdf_faster_forward": True,
        "pdf_overshooting_joints_forward": [],
        "pid_overshoots_reverse": True,
        "pdf_aperiodic_reverse": False,
        "pdf_faster_reverse": True,
        "pdf_overshooting_joints_reverse": ["joint2", "joint3"],
    }
    # with gravity feed-forward only joint 3 still overshoots on the way back, by 0.25 %
    assert nikolic_claims(True)["claims"]["pdf_overshooting_joints_reverse"] == ["joint3"]
    # the paper's PID gains put the P kick of joints 1 and 3 at M_max for the 1 rad step: the kick
    # K_i K_P / R with the printed K_P = 33.3 is 33.3/33.372 of it
    assert STEPS[False, "forward", "pid"][2][0] == pytest.approx(PAPER["pid"]["K_P"][0] / 33.372062, rel=1e-6)


def test_gravity_feedforward_removes_joint2_gravity_overshoot(nikolic_claims):
    # the PID's joint 2 falls past the target from the unstable upright pose (85 %); feed-forward of
    # G(q) leaves the 17 % that the PID zeros give on every joint
    before = nikolic_claims(False)["runs"]["forward"]["pid"]["overshoot"][1]
    after = nikolic_claims(True)["runs"]["forward"]["pid"]["overshoot"][1]
    assert (before, after) == pytest.approx((0.8510331, 0.1743268), rel=1e-5)


def test_gripper_sinusoid_tracking_is_the_linear_loops(gripper_tracking_run):
    """Joint 4 (decoupled from 1-3, far from saturation) tracks with the error the single-joint PDF
    loop predicts: |1 − T(jω)| A with T = g K_I / (J s³ + (B + g K_D2) s² + g K_D1 s + g K_I)."""
    g = gripper_tracking_run
    s = M["sinusoid"]
    j = nikolic_robot(gripper=True).joint_model(3, [np.zeros(4)])
    K_I, K_D1, K_D2 = (PAPER["pdf"][k][3] for k in ("K_I", "K_D1", "K_D2"))
    gain, x = j.gain * M["K_theta"], 1j * s["omega"]
    T = (
        gain
        * K_I
        / (j.J_ef_max * x**3 + (j.B_ef + j.b + j.gain * K_D2) * x**2 + j.gain * K_D1 * x + gain * K_I)
    )
    predicted = abs(1 - T) * s["amplitude"]
    assert predicted == pytest.approx(0.1133988, rel=1e-6)
    # the simulated maximum after the first period equals it (rtol 1e-6; the transient is gone)
    assert g["max_abs_error_rad"][3] == pytest.approx(predicted, rel=2e-4)
    assert g["rms_error_joint4_rad"] == pytest.approx(0.0802189, rel=1e-4)
    assert g["peak_torque_over_M_max"][3] == pytest.approx(0.0932908, rel=1e-4)
    # joints 1-3 hold the upright pose (no gravity torque there)
    assert max(g["max_abs_error_rad"][:3]) < 1e-4


def test_app_layer_json_contract(nikolic_designs):
    from servosynth import methods
    from servosynth.spec import parse_spec

    pid_pdf = methods.get("pid_pdf")
    data = yaml.safe_load(EX_PATH.read_text())
    data["method"].update(
        nlp_cross_check=False, coupled_K_I=False, schedule_steps=[1.0, 1.5], coupled_schedule_steps=None
    )
    spec = parse_spec(data)
    design = pid_pdf.synth(spec)
    res = design.to_json()
    assert [j["name"] for j in res["joints"]] == ["joint1", "joint2", "joint3", "joint4"]
    for j in res["joints"]:
        assert set(j["pid"]) == {"K_P", "K_I", "K_D", "omega_n"}
        assert set(j["pdf"]) == {"K_I", "K_D1", "K_D2"}
        assert j["J_ef"][0] <= j["J_ef"][1]
    assert res["method"] == "pid_pdf" and res["cost"] is None
    # the app layer reports exactly the synthesis layer's single-joint designs (test_nikolic_design pins them)
    for i, d in enumerate(nikolic_designs):
        for kind, names in (("pid", ("K_P", "K_I", "K_D", "omega_n")), ("pdf", ("K_I", "K_D1", "K_D2"))):
            for n in names:
                assert res["gains"][f"joint{i + 1}.{kind}.{n}"] == getattr(getattr(d, kind), n), (i, kind, n)
    # the slowest single-joint closed-loop pole (max real part over PID and PDF, every joint)
    assert res["spectral_radius"] == pytest.approx(-0.7642963, rel=1e-5)
    json.dumps(res)  # serialisable
    assert set(res["gains"]) == set(pid_pdf.gain_names(spec))
    assert "joint1" in pid_pdf.summary(design)


@pytest.mark.slow
def test_coupled_K_I_explains_lower_paper_values_for_joints_2_and_3():
    """Single-joint K_I for joints 2, 3 is ~2x Table 2; on the coupled robot with the gripper it drops."""
    from servosynth.synthesis.pid_pdf import design_joint
    from servosynth.verification.nikolic import coupled_K_I_sweep, pdf_servos

    rg = nikolic_robot(gripper=True)
    q0 = np.zeros(4)
    q1 = np.r_[np.full(3, M["step"]), 0.0]
    single = [design_joint(rg.joint_model(i, [q0, q1])).pdf for i in range(4)]
    # joints 1-3 designed on the three-segment robot, as Table 2's K_D2 are
    r3 = nikolic_robot()
    single[:3] = [design_joint(r3.joint_model(i, [q0[:3], q1[:3]])).pdf for i in range(3)]
    K0 = np.array([d.K_I for d in single])
    s = pdf_servos(rg, K0, [d.K_D1 for d in single], [d.K_D2 for d in single], q0)
    _, log = coupled_K_I_sweep(rg, s, q0, q1, 8.0, [0, 1, 2], TOL, 1.5, rtol=2e-2)
    K = np.array([e["K_I"] for e in log])
    # each bisection stops within 2 % (rtol) of its bound; joint 2 is held by the gravity torque at
    # the target pose (saturation), joints 1 and 3 by overshoot
    assert K == pytest.approx([290.333, 145.859, 421.785], rel=2e-2)
    assert [e["limit"] for e in log] == ["overshoot", "saturation", "overshoot"]
    assert K0 == pytest.approx([314.9375, 252.296875, 710.375, 2522.0], rel=1e-4)
    # against Table 2: joints 2 and 3 come down from about twice the paper's K_I to +17 % and +7 %
    assert K / PAPER["pdf"]["K_I"][:3] == pytest.approx([1.008, 1.167, 1.068], abs=0.025)


@pytest.mark.slow
def test_single_joint_K_I_overshoots_on_the_coupled_robot():
    """verify with the single-joint K_I (no coupled sweep): the coupled robot overshoots on joints 2, 3."""
    from servosynth import methods
    from servosynth.spec import parse_spec

    pid_pdf = methods.get("pid_pdf")
    data = yaml.safe_load(EX_PATH.read_text())
    data["method"].update(
        nlp_cross_check=False, coupled_K_I=False, schedule_steps=[1.0], coupled_schedule_steps=None
    )
    spec = parse_spec(data)
    result = pid_pdf.verify(spec, pid_pdf.synth(spec).gains)
    res = result.to_json()
    assert res["passed"] is False
    # every joint overshoots the forward step (joint 3 the most: the failing requirement's value)
    assert res["claims"]["pdf_overshooting_joints_forward"] == ["joint1", "joint2", "joint3"]
    assert res["runs"]["forward"]["pdf"]["overshoot"] == pytest.approx(
        [0.0053288, 0.0899739, 0.0977372], rel=1e-5
    )
    req = res["requirements"]["overshoot"]
    assert req["pass"] is False and req["limit"] == TOL and req["value"] == pytest.approx(0.0977372, rel=1e-5)
    assert res["claims"]["pid_overshoots_forward"]
    # the gripper sinusoid with the single-joint gains (K_I4 = 2522, K_D2 = 2.375)
    assert res["gripper_sinusoid"]["max_abs_error_rad"][3] == pytest.approx(0.1084492, rel=2e-4)
    assert "gripper sinusoid" in pid_pdf.verify_summary(result)
