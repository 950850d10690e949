"""Tests of the multi-joint robot simulator against analytic solutions and tight-tolerance references."""

from __future__ import annotations

import control
import matplotlib
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from servosynth.verification.references import PointToPoint, Step, Waypoints
from servosynth.verification.robot import RobotSolution, simulate_robot, siso_state_space

matplotlib.use("Agg")


# ----------------------------------------------------------------------------------------------
# Example plants and controllers
# ----------------------------------------------------------------------------------------------


class Mass:
    """1-DOF: ``m qdd = tau - b qd - f_c``."""

    n_joints = 1

    def __init__(self, m=2.0, b=0.5, coulomb=0.0):
        self.m, self.b, self.coulomb = m, b, np.array([coulomb], float)

    def mass_matrix(self, q):
        return np.array([[self.m]])

    def bias_torque(self, q, qd):
        return self.b * qd


class Arm:
    """Planar two-link arm (vertical plane when g > 0), viscous friction per joint."""

    n_joints = 2

    def __init__(
        self,
        m1=2.0,
        m2=1.0,
        l1=0.5,
        lc1=0.25,
        lc2=0.2,
        I1=0.05,
        I2=0.02,
        g=0.0,
        b=(0.1, 0.05),
        coulomb=(0.0, 0.0),
    ):
        self.a = I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2)
        self.bb = m2 * l1 * lc2
        self.d = I2 + m2 * lc2**2
        self.g1, self.g2 = (m1 * lc1 + m2 * l1) * g, m2 * lc2 * g
        self.b = np.array(b, float)
        self.coulomb = np.array(coulomb, float)

    def mass_matrix(self, q):
        c = np.cos(q[1])
        return np.array([[self.a + 2 * self.bb * c, self.d + self.bb * c], [self.d + self.bb * c, self.d]])

    def bias_torque(self, q, qd):
        h = self.bb * np.sin(q[1])
        cor = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
        c12 = np.cos(q[0] + q[1])
        grav = np.array([self.g1 * np.cos(q[0]) + self.g2 * c12, self.g2 * c12])
        return cor + grav + self.b * qd


class Torque:
    """Open loop: command ``u(t)``."""

    n_states = 0

    def __init__(self, fun):
        self.fun = fun

    def derivative(self, t, xc, q, qd, ref):
        return np.zeros(0)

    def output(self, t, xc, q, qd, ref):
        return np.asarray(self.fun(t), float)


class PD:
    n_states = 0

    def __init__(self, kp, kd):
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)

    def derivative(self, t, xc, q, qd, ref):
        return np.zeros(0)

    def output(self, t, xc, q, qd, ref):
        return self.kp * (ref[0] - q) + self.kd * (ref[1] - qd)


class PID:
    """Continuous PID, state = integral of the position error."""

    n_states = 2

    def __init__(self, kp, ki, kd):
        self.kp, self.ki, self.kd = (np.asarray(x, float) for x in (kp, ki, kd))

    def derivative(self, t, xc, q, qd, ref):
        return ref[0] - q

    def output(self, t, xc, q, qd, ref):
        return self.kp * (ref[0] - q) + self.ki * xc + self.kd * (ref[1] - qd)


class SampledPID:
    """Digital PID with a forward-Euler error integrator (state = integral of the error)."""

    def __init__(self, T, kp, ki, kd):
        self.T = T
        self.kp, self.ki, self.kd = (np.asarray(x, float) for x in (kp, ki, kd))

    def initial_state(self):
        return np.zeros(2)

    def step(self, state, q, qd, ref):
        e = ref[0] - q
        u = self.kp * e + self.ki * state + self.kd * (ref[1] - qd)
        return u, state + self.T * e


def arm_rhs(arm, tau_fun):
    def f(t, x):
        q, qd = x[:2], x[2:]
        return np.concatenate(
            [qd, np.linalg.solve(arm.mass_matrix(q), tau_fun(t, q, qd) - arm.bias_torque(q, qd))]
        )

    return f


PICK = Waypoints([[0.0, 0.0], [1.0, -0.8], [1.0, -0.8], [0.0, 0.0]], [2.0, 1.0, 2.0])
REST = Step([0.0])  # one joint, zero reference


# ----------------------------------------------------------------------------------------------
# Accuracy against analytic and tight references
# ----------------------------------------------------------------------------------------------


def test_one_dof_viscous_constant_torque_matches_analytic():
    m, b, tau0 = 2.0, 0.5, 1.5
    sol = simulate_robot(Mass(m, b), Torque(lambda t: [tau0]), REST, 10.0, output_dt=0.01)
    t = sol.t
    qd = tau0 / b * (1 - np.exp(-b * t / m))
    q = tau0 / b * (t - m / b * (1 - np.exp(-b * t / m)))
    assert sol.stats["success"] and not sol.diverged
    assert np.max(np.abs(sol.q[:, 0] - q)) < 1e-8 * np.max(np.abs(q))
    assert np.max(np.abs(sol.qd[:, 0] - qd)) < 1e-8 * np.max(np.abs(qd))
    np.testing.assert_allclose(sol.tau[:, 0], tau0, rtol=0, atol=1e-15)


def test_saturated_command_with_sliding_friction_matches_analytic():
    # command 10 N·m clipped to 2 N·m; moving forward against 0.5 N·m of Coulomb friction
    m, b, c, lim, v0 = 2.0, 0.5, 0.5, 2.0, 0.3
    sol = simulate_robot(
        Mass(m, b, c),
        Torque(lambda t: [10.0]),
        REST,
        8.0,
        torque_limit=lim,
        qd0=[v0],
        output_dt=0.02,
    )
    t, a = sol.t, (lim - c) / b
    qd = a + (v0 - a) * np.exp(-b * t / m)
    q = a * t + (v0 - a) * m / b * (1 - np.exp(-b * t / m))
    assert np.max(np.abs(sol.q[:, 0] - q)) < 1e-8 * np.max(np.abs(q))
    assert np.max(np.abs(sol.qd[:, 0] - qd)) < 1e-8
    assert np.all(np.abs(sol.tau) <= lim) and np.allclose(sol.friction, c)
    assert sol.stats["n_stick_intervals"] == 0


@pytest.mark.slow
def test_two_link_pid_matches_dop853_reference():
    arm = Arm(g=9.81)
    ctrl = PID([100.0, 50.0], [30.0, 20.0], [20.0, 10.0])
    sol = simulate_robot(arm, ctrl, PICK, 5.0, output_dt=0.01, rtol=1e-10, atol=1e-12)

    def f(t, x):
        q, qd, xc = x[:2], x[2:4], x[4:]
        r = PICK.derivatives(t)
        tau = ctrl.output(t, xc, q, qd, r)
        qdd = np.linalg.solve(arm.mass_matrix(q), tau - arm.bias_torque(q, qd))
        return np.concatenate([qd, qdd, ctrl.derivative(t, xc, q, qd, r)])

    ref = solve_ivp(f, (0, 5.0), np.zeros(6), method="DOP853", rtol=1e-12, atol=1e-14, t_eval=sol.t)
    err_q = np.max(np.abs(sol.q - ref.y[:2].T))
    err_qd = np.max(np.abs(sol.qd - ref.y[2:4].T))
    assert err_q < 1e-7 and err_qd < 1e-6, (err_q, err_qd)
    # default tolerances are still close
    sol8 = simulate_robot(arm, ctrl, PICK, 5.0, output_dt=0.01)
    assert np.max(np.abs(sol8.q - ref.y[:2].T)) < 1e-6


@pytest.mark.slow
def test_coupled_torque_saturation_matches_dop853_reference():
    arm = Arm(g=9.81)
    ctrl = PD([400.0, 200.0], [40.0, 20.0])
    lim = np.array([6.0, 2.0])
    ref = Step([1.0, -0.8])
    sol = simulate_robot(arm, ctrl, ref, 1.5, q0=[0.0, 0.0], torque_limit=lim, output_dt=0.01)

    def tau(t, q, qd):
        return np.clip(ctrl.output(t, None, q, qd, ref.derivatives(t)), -lim, lim)

    r = solve_ivp(
        arm_rhs(arm, tau), (0, 2.0), np.zeros(4), method="DOP853", rtol=1e-13, atol=1e-15, t_eval=sol.t
    )
    assert np.max(np.abs(sol.q - r.y[:2].T)) < 1e-8
    assert np.all(np.abs(sol.tau) <= lim) and np.any(np.abs(sol.tau[:, 1]) == lim[1])


def test_payload_schedule_and_disturbance_match_analytic():
    b, tau0, d0, t_s = 0.5, 1.0, 0.5, 1.0
    light, heavy = Mass(2.0, b), Mass(4.0, b)
    sol = simulate_robot(
        light,
        Torque(lambda t: [tau0]),
        REST,
        3.0,
        output_dt=0.01,
        robot_schedule=[(t_s, heavy)],
        disturbance=lambda t: [d0],
    )
    a = (tau0 + d0) / b
    t = sol.t
    v1 = a * (1 - np.exp(-b * t_s / 2.0))
    qd = np.where(t <= t_s, a * (1 - np.exp(-b * t / 2.0)), a + (v1 - a) * np.exp(-b * (t - t_s) / 4.0))
    np.testing.assert_allclose(sol.qd[:, 0], qd, atol=1e-9)
    np.testing.assert_allclose(sol.tau[:, 0], tau0 + d0)


# ----------------------------------------------------------------------------------------------
# Stick-slip
# ----------------------------------------------------------------------------------------------


def test_stuck_joint_stays_stuck_while_the_coupled_joint_moves():
    arm = Arm(coulomb=(1.0, 0.3))
    tau = np.array([0.4, 0.5])  # joint 1 below its level even with joint 2's reaction; joint 2 above
    q0 = np.array([0.2, 0.5])
    sol = simulate_robot(arm, Torque(lambda t: tau), Step([0.0, 0.0], offset=q0), 2.0, q0=q0, output_dt=0.01)
    assert sol.stats["success"]
    assert np.all(sol.qd[:, 0] == 0.0) and np.all(sol.q[:, 0] == q0[0]) and np.all(sol.stuck[:, 0])
    assert np.all(np.abs(sol.friction[:, 0]) <= 1.0) and not sol.stuck[1:, 1].any()

    # reference: joint 2 alone with joint 1 locked, M22 qdd2 = tau2 - bias2 - f2
    def f(t, x):
        q = np.array([q0[0], x[0]])
        qd = np.array([0.0, x[1]])
        return [
            x[1],
            (tau[1] - arm.bias_torque(q, qd)[1] - 0.3 * np.sign(x[1] or 1.0)) / arm.mass_matrix(q)[1, 1],
        ]

    ref = solve_ivp(f, (0, 2.0), [q0[1], 0.0], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=sol.t)
    assert np.max(np.abs(sol.q[:, 1] - ref.y[0])) < 1e-8
    # holding torque from the constrained dynamics: f1 = tau1 - bias1 - M12 qdd2
    i = len(sol.t) // 2
    q, qd = sol.q[i], sol.qd[i]
    M = arm.mass_matrix(q)
    qdd2 = (tau[1] - arm.bias_torque(q, qd)[1] - 0.3) / M[1, 1]
    assert sol.friction[i, 0] == pytest.approx(tau[0] - arm.bias_torque(q, qd)[0] - M[0, 1] * qdd2, rel=1e-12)


def test_ramped_torque_breaks_away_at_the_level():
    m, c, k = 2.0, 0.8, 0.5  # no viscous friction: after breakaway qd = k (t - t*)^2 / (2 m)
    sol = simulate_robot(Mass(m, 0.0, c), Torque(lambda t: [k * t]), REST, 4.0)
    t_star = c / k
    t_break = sol.t[np.flatnonzero(sol.stuck[:, 0])[-1]]
    assert t_break == pytest.approx(t_star, abs=1e-10)
    assert np.all(sol.qd[sol.t < t_star, 0] == 0.0)
    after = sol.t > t_star
    dt = sol.t[after] - t_star
    np.testing.assert_allclose(sol.q[after, 0], k * dt**3 / (6 * m), rtol=1e-7, atol=1e-12)
    assert sol.stats["n_events"] >= 1 and sol.stats["n_stick_intervals"] == 1


def test_coupled_breakaway_time_from_constrained_dynamics():
    # joint 1 stuck under a ramp while joint 2 (no Coulomb friction) swings under gravity; it breaks
    # away when its holding torque tau1 - bias1 - M12 qdd2 reaches the level
    arm = Arm(g=9.81, coulomb=(3.0, 0.0))
    q0 = np.array([np.pi / 2, 0.3])  # link 1 upright: no gravity torque on joint 1 at rest
    k = 2.0
    sol = simulate_robot(arm, Torque(lambda t: [k * t, 0.0]), Step([0.0, 0.0], offset=q0), 0.6, q0=q0)

    def f(t, x):
        q, qd = np.array([q0[0], x[0]]), np.array([0.0, x[1]])
        return [x[1], -arm.bias_torque(q, qd)[1] / arm.mass_matrix(q)[1, 1]]

    def holding(t, x):
        q, qd = np.array([q0[0], x[0]]), np.array([0.0, x[1]])
        M = arm.mass_matrix(q)
        qdd2 = -arm.bias_torque(q, qd)[1] / M[1, 1]
        return abs(k * t - arm.bias_torque(q, qd)[0] - M[0, 1] * qdd2) - 3.0

    holding.terminal = True
    ref = solve_ivp(f, (0, 0.6), [q0[1], 0.0], method="DOP853", rtol=1e-12, atol=1e-14, events=holding)
    t_star = ref.t_events[0][0]
    t_break = sol.t[np.flatnonzero(~sol.stuck[:, 0])[0]]
    assert 0.1 < t_star < 0.6
    assert t_break == pytest.approx(t_star, abs=1e-8)


def test_coasting_joint_stops_and_stays_stopped():
    m, b, c, v0 = 1.5, 0.4, 0.6, 2.0
    sol = simulate_robot(Mass(m, b, c), Torque(lambda t: [0.3]), REST, 10.0, qd0=[v0])
    # sliding: m qdd = 0.3 - b qd - c, stops when qd = 0 and stays (|0.3| < c)
    a = (0.3 - c) / b
    t_s = m / b * np.log((v0 - a) / -a)
    q_s = a * t_s + (v0 - a) * m / b * (1 - np.exp(-b * t_s / m))
    first_stuck = np.flatnonzero(sol.stuck[:, 0])[0]
    assert sol.t[first_stuck] == pytest.approx(t_s, abs=1e-9)
    assert np.all(sol.stuck[first_stuck:, 0]) and np.all(sol.qd[first_stuck:, 0] == 0.0)
    assert np.all(sol.q[first_stuck:, 0] == sol.q[first_stuck, 0])
    assert sol.q[first_stuck, 0] == pytest.approx(q_s, rel=1e-9)
    assert sol.friction[-1, 0] == pytest.approx(0.3)


def test_sliding_joint_reverses_when_the_torque_exceeds_the_level():
    m, b, c, tau0, v0 = 1.0, 0.0, 0.5, -1.5, 1.0
    sol = simulate_robot(Mass(m, b, c), Torque(lambda t: [tau0]), REST, 2.0, qd0=[v0], output_dt=0.01)
    t1 = v0 / ((c - tau0) / m)  # decelerates at (tau0 - c)/m, then accelerates back at (tau0 + c)/m
    q1 = v0 * t1 / 2
    t = sol.t
    q = np.where(t <= t1, v0 * t + (tau0 - c) / m * t**2 / 2, q1 + (tau0 + c) / m * (t - t1) ** 2 / 2)
    np.testing.assert_allclose(sol.q[:, 0], q, atol=1e-9)
    assert sol.stats["n_stick_intervals"] == 0 and sol.stats["n_events"] == 1


# ----------------------------------------------------------------------------------------------
# Stiff parasitic dynamics
# ----------------------------------------------------------------------------------------------


def _lag(tc):
    return ([1.0], [tc, 1.0])


def test_stiff_actuator_converges_to_the_rigid_loop_at_order_tau():
    arm = Arm(g=9.81, coulomb=(0.0, 0.0))
    ctrl = PD([100.0, 50.0], [20.0, 10.0])
    ref = PointToPoint([0.0, 0.0], [1.0, -0.8], 1.5)
    base = simulate_robot(arm, ctrl, ref, 2.0, output_dt=0.005)
    errs = []
    for scale in (1.0, 0.5):
        sol = simulate_robot(
            arm, ctrl, ref, 2.0, actuator=[_lag(1e-4)] * 2, parasitic_scale=scale, output_dt=0.005
        )
        assert sol.stats["success"] and not sol.diverged
        errs.append(np.max(np.abs(sol.q - base.q)))
    assert errs[0] < 1e-3
    assert 1.8 < errs[0] / errs[1] < 2.2, errs
    # parasitic_scale is exactly a time-constant scaling
    s2 = simulate_robot(arm, ctrl, ref, 2.0, actuator=[_lag(2e-4)] * 2, output_dt=0.005)
    s1 = simulate_robot(arm, ctrl, ref, 2.0, actuator=[_lag(1e-4)] * 2, parasitic_scale=2.0, output_dt=0.005)
    assert np.max(np.abs(s1.q - s2.q)) < 1e-9


@pytest.mark.slow
def test_high_order_sensors_and_friction_integrate_without_blow_up():
    arm = Arm(coulomb=(0.5, 0.2))
    ctrl = PD([100.0, 50.0], [20.0, 10.0])
    rng = np.random.default_rng(1)

    def sensor(order):
        w = 10 ** rng.uniform(3.6, 4.4, order)
        p = -w.astype(complex)
        return control.tf(*(np.real(np.poly(x)) for x in ([], p))) * float(np.prod(w))

    kw = dict(
        actuator=[_lag(1e-4)] * 2, position_sensor=[sensor(3)] * 2, velocity_sensor=[sensor(7), sensor(10)]
    )
    sol = simulate_robot(arm, ctrl, PICK, 5.0, output_dt=0.01, **kw)
    tight = simulate_robot(arm, ctrl, PICK, 5.0, output_dt=0.01, rtol=1e-10, atol=1e-12, **kw)
    rigid = simulate_robot(arm, ctrl, PICK, 5.0, output_dt=0.01)
    assert sol.stats["success"] and not sol.diverged
    assert sol.stats["nfev"] < 100_000  # a blow-up or an explicit-like crawl needs far more
    # the default tolerances follow the tight run (observed 1.6e-10) through 5 stick intervals, and
    # the sensors matter: without them the arm ends 5e-4 rad elsewhere
    assert np.max(np.abs(sol.q - tight.q)) < 1e-8
    assert np.max(np.abs(rigid.q - tight.q)) > 1e-4
    assert sol.stats["n_stick_intervals"] == tight.stats["n_stick_intervals"] >= 2


def test_siso_blocks_reproduce_their_frequency_response():
    rng = np.random.default_rng(0)
    poles = []
    for _ in range(5):
        w, z = 10 ** rng.uniform(3.5, 4.7), rng.uniform(0.2, 0.9)
        poles += [complex(-z * w, w * np.sqrt(1 - z * z)), complex(-z * w, -w * np.sqrt(1 - z * z))]
    zeros = [complex(-2e4, 1e4), complex(-2e4, -1e4), -5e4]
    k = float(np.real(np.prod(-np.array(poles)) / np.prod(-np.array(zeros))))
    num, den = np.real(np.poly(zeros)) * k, np.real(np.poly(poles))
    blocks = {
        "tf10": ((num, den), lambda s: np.polyval(num, s) / np.polyval(den, s)),
        "control_tf10": (control.tf(num, den), lambda s: np.polyval(num, s) / np.polyval(den, s)),
        "triple_pole": (([1.0], [1e-12, 3e-8, 3e-4, 1.0]), lambda s: 1 / (1e-4 * s + 1) ** 3),
        "zpk": (([-2e4], [-1e4, -3e4], 1.5), lambda s: 1.5 * (s + 2e4) / ((s + 1e4) * (s + 3e4))),
        "ss_with_D": (
            control.ss([[-1e4, 0], [1e4, -2e4]], [[1e4], [0]], [[0, 2]], 0.5),
            lambda s: 0.5 + 2e8 / ((s + 1e4) * (s + 2e4)),
        ),
        "complex_zeros_real_poles": (
            ([1e-8, 1e-5, 1.0], [2e-8, 3e-4, 1.0]),
            lambda s: (1e-8 * s**2 + 1e-5 * s + 1) / (2e-8 * s**2 + 3e-4 * s + 1),
        ),
    }
    for name, (blk, G) in blocks.items():
        for scale in (1.0, 3.0):
            A, B, C, D = siso_state_space(blk, scale)
            assert np.linalg.cond(A) < 1e4, name
            for w in (0.0, 10.0, 1e3, 1e4, 3e4, 1e5):
                s = 1j * w
                g = (C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B)).item() + D
                assert abs(g - G(scale * s)) <= 1e-12 * max(1.0, abs(G(scale * s))), (name, w)
    assert siso_state_space(None)[3] == 1.0
    with pytest.raises(ValueError):
        siso_state_space(([1.0], [1e-4, -1.0]))


# ----------------------------------------------------------------------------------------------
# Sampled controllers
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0.0, 3.8e-3])
def test_sampled_controller_with_zoh_and_delay_matches_a_hand_written_loop(delay):
    arm = Arm(g=9.81)
    T = 8e-3
    ctrl = SampledPID(T, [60.0, 20.0], [20.0, 10.0], [4.0, 1.0])
    ref = PointToPoint([0.0, 0.0], [0.8, -0.6], 1.0)
    t_final = 1.6
    sol = simulate_robot(
        arm, ctrl, ref, t_final, computational_delay=delay, output_dt=T, rtol=1e-10, atol=1e-12
    )

    x = np.zeros(4)
    state, u_prev = ctrl.initial_state(), np.zeros(2)
    qs = [x[:2].copy()]
    n_samples = int(round(t_final / T))
    for k in range(n_samples):
        tk = k * T
        u, state = ctrl.step(state, x[:2].copy(), x[2:].copy(), ref.derivatives(tk))
        pieces = [(tk, tk + delay, u_prev), (tk + delay, tk + T, u)] if delay else [(tk, tk + T, u)]
        for a, b, uu in pieces:
            r = solve_ivp(
                arm_rhs(arm, lambda t, q, qd, uu=uu: uu), (a, b), x, method="DOP853", rtol=1e-12, atol=1e-14
            )
            x = r.y[:, -1]
        u_prev = u
        qs.append(x[:2].copy())
    qs = np.array(qs)
    assert sol.t.size == qs.shape[0]
    assert np.max(np.abs(sol.q - qs)) < 1e-8
    # commands are held: within one sample the recorded u is constant
    assert sol.stats["n_segments"] >= n_samples


class Staircase:
    """Sampled command ``u_k = step * k``."""

    def __init__(self, T, step):
        self.T, self.step_size = T, step

    def initial_state(self):
        return 0

    def step(self, k, q, qd, ref):
        return np.array([self.step_size * k]), k + 1


def test_stuck_joint_breaks_away_at_the_zoh_instant_that_exceeds_the_level():
    # u_k = 0.3 k applied at kT + delay: the first command above the 1 N·m level is u_4 = 1.2, at 4T + d
    m, c, T, d = 1.0, 1.0, 0.01, 0.004
    sol = simulate_robot(Mass(m, 0.0, c), Staircase(T, 0.3), REST, 0.06, computational_delay=d)
    t_break = sol.t[np.flatnonzero(~sol.stuck[:, 0])[0]]
    assert t_break == pytest.approx(4 * T + d, abs=1e-12)
    assert np.all(sol.qd[sol.t < 4 * T + d, 0] == 0.0)
    i = np.flatnonzero(np.isclose(sol.t, 5 * T + d))[0]  # first row at the next update (left limit)
    assert sol.qd[i, 0] == pytest.approx((1.2 - c) / m * T, rel=1e-9)


# ----------------------------------------------------------------------------------------------
# Divergence, reference shapes, result object
# ----------------------------------------------------------------------------------------------


def test_unstable_loop_stops_early_with_diverged_flag_at_the_bound():
    arm = Arm()
    ctrl = PD([-20.0, -10.0], [0.0, 0.0])  # positive feedback
    ref = Step([0.1, 0.1])
    sol = simulate_robot(arm, ctrl, ref, 50.0, q0=[0.0, 0.0], q_bound=10.0)
    assert sol.diverged and sol.t_diverged < 50.0
    assert np.max(np.abs(sol.q[-1])) == pytest.approx(10.0, rel=1e-8)
    sol_e = simulate_robot(arm, ctrl, ref, 50.0, q0=[0.0, 0.0], error_bound=0.5)
    assert sol_e.diverged and sol_e.t_diverged < sol.t_diverged
    assert np.max(np.abs(sol_e.tracking_error()[-1])) == pytest.approx(0.5, rel=1e-8)
    stable = simulate_robot(arm, PD([20.0, 10.0], [5.0, 3.0]), ref, 5.0, q0=[0.0, 0.0], error_bound=0.5)
    assert not stable.diverged and stable.t_diverged is None


def test_a_scalar_reference_on_one_joint_is_the_one_vector_reference():
    m, b = 2.0, 0.5
    ctrl = PD([20.0], [3.0])
    runs = [
        simulate_robot(Mass(m, b, 0.2), ctrl, ref, 2.0, output_dt=0.01) for ref in (Step(0.5), Step([0.5]))
    ]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    np.testing.assert_array_equal(runs[0].ref, runs[1].ref)
    with pytest.raises(ValueError, match="one value per joint"):
        simulate_robot(Arm(), ctrl, Step(0.5), 1.0)


def test_solution_helpers_and_plot():
    arm = Arm(coulomb=(0.2, 0.1))
    sol = simulate_robot(arm, PD([50.0, 30.0], [10.0, 5.0]), PICK, 5.0, output_dt=0.01)
    assert isinstance(sol, RobotSolution)
    e = sol.tracking_error()
    assert e.shape == sol.q.shape and np.allclose(e, sol.ref - sol.q)
    assert np.allclose(sol.max_abs_error(), np.max(np.abs(e), axis=0))
    for key in ("solver", "n_events", "n_stick_intervals", "nfev", "wall_time_s", "success", "message"):
        assert key in sol.stats
    fig = sol.plot()
    assert len(fig.axes) == 3
