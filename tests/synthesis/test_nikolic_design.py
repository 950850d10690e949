"""Nikolić & Milivojević: plant from link data, PID pole placement and PDF gains against the paper."""

import numpy as np
import pytest

from servosynth.plants.nikolic import U9M4T, U12M4T, nikolic_robot
from servosynth.synthesis.pid_pdf import (
    pdf_step_saturated,
    pid_gains,
)
from tests.support import example, rounds_to, units_off

EX = example("nikolic_rzryry")
PAPER = EX["paper"]
M = EX["method"]

# Our single-joint designs (J_ef over the start and target pose). Numerics: ω_n by bisection to rtol
# 1e-6 (the gains go as ω_n², hence 1e-5), K_I by bisection to rtol 1e-4, K_D1 and K_D2 closed forms.
OURS = {
    "omega_n": [0.83557090, 0.89131363, 1.88473415, 6.88496017],
    "K_P": [33.372062, 25.061471, 33.372073, 33.372074],
    "K_I": [12.869873, 10.309676, 29.029609, 106.04557],
    "K_D": [22.662855, 13.100477, 8.9811810, 1.0676936],
    "pdf_K_I": [314.9375, 252.296875, 710.375, 2522.0],
    "K_D1": [169.962674, 127.637036, 169.962674, 169.962674],
    "K_D2": [33.4326919, 20.6824948, 13.7558388, 2.37473971],
}


@pytest.fixture(scope="module")
def designs(nikolic_designs):
    return nikolic_designs


def test_dynamics_structure():
    r = nikolic_robot()
    q = np.array([0.3, 0.7, 0.5])
    M_ = r.mass_matrix(q)
    assert np.allclose(M_, M_.T) and np.all(np.linalg.eigvalsh(M_) > 0)
    p = r.params
    k = p.l2 * (p.m3 * p.a3 + p.m_t * p.l3)
    # eq (8): Coriolis term of joint 2 is -2 l2 (m3 a3 + m_t l3) sin θ3 θ2' θ3' - l2(...) sin θ3 θ3'^2
    c = r.bias_torque(q, [0, 1, 1]) - r.bias_torque(q, [0, 0, 0]) - r.viscous() * [0, 1, 1]
    assert c[1] == pytest.approx(-3 * k * np.sin(q[2]), rel=1e-12)
    # eq (8)/(9) gravity: -(m2 a2 + (m3 + m_t) l2) g sin θ2 - (m3 a3 + m_t l3) g sin(θ2 + θ3)
    G = r.gravity(q)
    g3 = -(p.m3 * p.a3 + p.m_t * p.l3) * p.g * np.sin(q[1] + q[2])
    assert G[2] == pytest.approx(g3) and G[1] == pytest.approx(
        -(p.m2 * p.a2 + (p.m3 + p.m_t) * p.l2) * p.g * np.sin(q[1]) + g3
    )
    # H22 max at θ3 = 0 includes the m_t l2² term that eq (8) drops
    H22 = (
        p.m2 * p.a2**2
        + p.J2[1]
        + p.m3 * p.a3**2
        + (p.m3 + p.m_t) * p.l2**2
        + p.m_t * p.l3**2
        + p.J3[1]
        + 2 * k
    )
    assert r.link_inertia([0, 0.4, 0])[1, 1] == pytest.approx(H22)


def test_pid_pole_placement_at_the_saturation_omega_n(designs):
    for i, d in enumerate(designs):
        assert d.pid.omega_n == pytest.approx(OURS["omega_n"][i], rel=2e-6), i
        for name in ("K_P", "K_I", "K_D"):
            assert getattr(d.pid, name) == pytest.approx(OURS[name][i], rel=1e-5), (i, name)
        # every search stops where the 1 rad step's P kick K_i K_P / R reaches M_max
        assert d.pid.peak_torque == pytest.approx(d.joint.motor.M_max, rel=1e-4)
        # the poles are where eqs (17)-(19) put them: a double pole at -ζω_n and p3 = 6ζω_n
        w = d.pid.omega_n
        assert np.sort(d.pid.poles(d.joint).real) == pytest.approx([-6 * w, -w, -w], rel=1e-6)


def test_pid_gains_against_section_3(designs):
    """The printed gains agree with ours to about one unit of their last digit (33.37 prints as
    33.3, 12.87 as 12.8: the paper seems to truncate), joint 2 at the printed ω_n2 = 0.79."""
    pid = PAPER["pid"]
    joints = [d.joint for d in designs]
    ours = [(d.pid.K_P, d.pid.K_I, d.pid.K_D) for d in designs[:3]]
    ours[1] = pid_gains(joints[1], PAPER["omega_n"][1])
    names = ("K_P", "K_I", "K_D")
    off = {(i, n): units_off(k, pid[n][i]) for i in range(3) for n, k in zip(names, ours[i], strict=True)}
    assert max(off.values()) < 1.5, off
    assert units_off(designs[0].pid.omega_n, PAPER["omega_n"][0]) < 1  # 0.8356 printed 0.835
    # not reproduced: ω_n2 (0.8913 by saturation, 0.79 printed; kept at the printed one above) and
    # ω_n3 (1.833 printed, 1.8847 gives the printed gains; at 1.833 they would be 5-8 % off)
    assert designs[1].pid.omega_n / PAPER["omega_n"][1] - 1 == pytest.approx(0.1282, abs=1e-4)
    assert designs[2].pid.omega_n / PAPER["omega_n"][2] - 1 == pytest.approx(0.0282, abs=1e-4)
    at_printed = np.array(pid_gains(joints[2], PAPER["omega_n"][2]))
    assert at_printed == pytest.approx([31.565154, 26.704120, 8.6820875], rel=1e-7)
    assert at_printed / [pid[n][2] for n in ("K_P", "K_I", "K_D")] - 1 == pytest.approx(
        [-0.0521, -0.0760, -0.0353], abs=1e-3
    )


def test_pdf_gains(designs):
    for i, d in enumerate(designs):
        assert d.pdf.K_D1 == pytest.approx(OURS["K_D1"][i], rel=1e-9), i
        assert d.pdf.K_D2 == pytest.approx(OURS["K_D2"][i], rel=1e-8), i
        assert d.pdf.K_I == pytest.approx(OURS["pdf_K_I"][i], rel=1e-4), i
        s = d.pdf.K_I_search
        assert s.limit == ("saturation" if i == 3 else "overshoot"), i
        assert s.overshoot <= M["overshoot_tol"] + 1e-12 and s.peak_torque <= d.joint.motor.M_max * (1 + 1e-9)
    # the K_D1 of eq (27) with c = 8: the same for the three U9M4T joints
    assert designs[0].pdf.K_D1 == designs[2].pdf.K_D1 == designs[3].pdf.K_D1


def test_pdf_gains_against_table_2(designs):
    pdf = PAPER["pdf"]
    # K_D1 and K_D2 round to the printed digits, except joint 2's K_D2 (20.68 vs 20.4, +1.4 %, not
    # explained; examples/nikolic_rzryry.md)
    for i, d in enumerate(designs):
        assert rounds_to(d.pdf.K_D1, pdf["K_D1"][i]), i
        assert rounds_to(d.pdf.K_D2, pdf["K_D2"][i]) == (i != 1), i
    assert designs[1].pdf.K_D2 / pdf["K_D2"][1] - 1 == pytest.approx(0.0139, abs=1e-4)
    # K_I on the single joint does not give Table 2: +9.4 % and +5.1 % for joints 1 and 4, about
    # twice for joints 2 and 3 (the coupled robot explains those: test_nikolic_coupled)
    ratio = [d.pdf.K_I / k for d, k in zip(designs, pdf["K_I"], strict=True)]
    assert ratio == pytest.approx([1.0935, 2.0184, 1.7984, 1.0508], abs=1e-3)


@pytest.mark.slow
def test_K_I_nlp_cross_check(designs, nikolic_nlp):
    for d, r in zip(designs, nikolic_nlp, strict=True):
        assert r.status == "Solve_Succeeded"
        assert r.active == d.pdf.K_I_search.limit
        # the RK4 grid of the NLP and the exact grid of the bisection differ by discretisation and
        # the bisection's rtol 1e-4 only (observed: at most 9e-5)
        assert r.K_I == pytest.approx(d.pdf.K_I, rel=2e-4)


def test_K_I_schedule_keeps_aperiodic(nikolic_gripper_schedule):
    fixed = nikolic_gripper_schedule  # the gripper joint is saturation-limited: K_I* depends on the step
    assert fixed.K_I == pytest.approx([2595.0, 2595.0, 2595.0, 2522.0, 1993.125, 1646.875], rel=1e-4)
    assert fixed.limits == ("overshoot",) * 3 + ("saturation",) * 3
    # the fixed K_I winds the saturated integrator up for the bigger steps (solve_ivp rtol 1e-8)
    assert fixed.fixed_overshoot[:4] == pytest.approx(0.0, abs=1e-9)
    assert fixed.fixed_overshoot[4:] == pytest.approx([0.015619, 0.083170], rel=1e-3)
    assert np.all(fixed.scheduled_overshoot <= M["overshoot_tol"] + 1e-6)


def test_motor_data_and_saturated_loop(designs):
    assert U9M4T.u_max == pytest.approx(1.4 * 1.025 / 0.043)
    assert U12M4T.b == pytest.approx(0.10167 * 0.10123 / 0.91)
    d = designs[3]
    r = pdf_step_saturated(d.joint, 2 * d.pdf.K_I, d.pdf.K_D1, d.pdf.K_D2, 1.5)
    assert r.peak_torque == pytest.approx(d.joint.motor.M_max, rel=1e-9)  # clipped at M_max
    assert r.overshoot == pytest.approx(0.63819, rel=1e-3)  # and winds up (solve_ivp rtol 1e-8)
