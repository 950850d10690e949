"""The CVODES strategy of simulate_robot against scipy's Radau at tight tolerance, on the papers' robots."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from servosynth.plants.kang_scara import KangScara
from servosynth.plants.nikolic import nikolic_robot
from servosynth.synthesis.robust_deterministic import design
from servosynth.verification import kang
from servosynth.verification.kang import PickAndPlace, instability, simulate_task
from servosynth.verification.nikolic import pid_servos, simulate_step
from servosynth.verification.references import PointToPoint, Ramp, Sinusoid, Step, Tabulated, Waypoints
from servosynth.verification.robot import Cvodes, ScipyImplicit, simulate_robot

EXAMPLES = Path(__file__).parents[2] / "examples"
KANG = yaml.safe_load((EXAMPLES / "kang_scara.yaml").read_text())
NIK = yaml.safe_load((EXAMPLES / "nikolic_rzryry.yaml").read_text())


def _kang_design(which):
    p = KANG["paper"][which]
    return design(KangScara(), p["Q"], p["gamma0"], p["gamma1"], p["epsilon"], p["rho"], lmi=False)


def _at_samples(sol, times):
    """The recorded state right after each time (right limits at ZOH instants)."""
    return sol.q[np.searchsorted(sol.t, times, side="right") - 1]


@pytest.mark.slow
def test_kang_sampled_task_with_delay_and_payload_matches_radau(monkeypatch):
    # the example's digital design (8 ms, 3.8 ms delay), payload picked mid-move: ZOH restarts, a robot
    # switch, stick-slip events; CVODES at the task's own tolerances against Radau at 1e-9
    d, task = (
        _kang_design("discrete_design"),
        PickAndPlace(((0.0, 0.0), (1.5, 1.5), (1.5, 1.5)), (0.5, 0.2), 0.3),
    )
    kw = dict(payload=KANG["plant"]["payload_range"][1], sample_time=0.008, computational_delay=0.0038)
    sols = {}
    for name, solver, tol in (
        ("radau", ScipyImplicit(), {"rtol": 1e-9, "atol": 1e-11}),
        ("cvodes", None, {}),
    ):
        run = kang.simulate_robot
        monkeypatch.setattr(kang, "simulate_robot", lambda *a, s=solver, r=run, **k: r(*a, **k, solver=s))
        sols[name] = simulate_task(KangScara(), d, task, **kw, **tol)
        monkeypatch.setattr(kang, "simulate_robot", run)
    cv, ra = sols["cvodes"], sols["radau"]
    assert cv.stats["solver"] == "casadi.cvodes" and cv.stats["solver_choice"] == "default"
    assert cv.stats["symbolic"] == {"robot": "traced", "reference": "traced"}
    assert cv.stats["n_events"] == ra.stats["n_events"] > 0 and cv.stats["n_stick_intervals"] > 0
    t = np.arange(0.0, task.t_final, 0.008)
    assert np.max(np.abs(_at_samples(cv, t) - _at_samples(ra, t))) < 1e-6


@pytest.mark.slow
def test_kang_parasitics_at_eight_mu_integrate_and_friction_really_sticks():
    # stiff parasitic blocks at 8 μ (unstable loop, large oscillation): CVODES integrates to the end
    # without failing; at 2 μ the arm comes to rest and both joints stick exactly (qd = 0, q frozen)
    d = _kang_design("continuous_design")
    t = KANG["method"]["task"]
    task = PickAndPlace(tuple(map(tuple, t["waypoints"])), tuple(t["durations"]))
    bad = simulate_task(KangScara(), d, task, scale=8.0)
    assert bad.stats["solver"] == "casadi.cvodes" and bad.stats["success"] and not bad.diverged
    assert instability(bad, task)[0]
    ok = simulate_task(KangScara(), d, task, scale=2.0)
    assert not instability(ok, task)[0]
    late = ok.t >= task.t_final - 0.3
    assert np.all(ok.stuck[late]) and np.all(ok.qd[late] == 0.0) and np.all(ok.q[late] == ok.q[late][0])


def test_nikolic_coupled_step_matches_radau():
    # the robot's dynamics are numeric CasADi functions behind buffers: CVODES calls them back (finite-
    # difference Jacobian of the robot part); saturated coupled PID step, all joints at once
    r = nikolic_robot()
    q0 = np.asarray(NIK["plant"]["start_pose"], float)
    pid = [np.array(NIK["paper"]["pid"][k][:3], float) for k in ("K_P", "K_I", "K_D")]
    servos = pid_servos(r, *pid, q0, NIK["method"]["K_theta"])
    q1, tf = q0 + NIK["method"]["step"], 0.3
    ref, _ = simulate_step(
        r, servos, q0, q1, tf, output_dt=tf / 60, rtol=1e-11, atol=1e-13, solver=ScipyImplicit()
    )
    cv, _ = simulate_step(r, servos, q0, q1, tf, output_dt=tf / 60, rtol=1e-8, atol=1e-10, solver=Cvodes())
    assert cv.stats["symbolic"]["robot"] == "callback" and cv.stats["success"]
    np.testing.assert_array_equal(cv.t, ref.t)
    assert np.max(np.abs(cv.q - ref.q)) < 1e-6
    assert np.max(np.abs(cv.tau - ref.tau)) < 1e-6 * np.max(np.abs(ref.tau))
    # the default for this robot stays Radau, and says why
    auto, _ = simulate_step(r, servos, q0, q1, 0.01)
    assert auto.stats["solver"] == "scipy.integrate.Radau" and "robot" in auto.stats["solver_choice"]


class _Pendulum:
    """Two uncoupled damped joints with a little Coulomb friction (numpy code that traces)."""

    n_joints = 2
    coulomb = np.array([0.05, 0.02])

    def mass_matrix(self, q):
        return np.diag([1.0 + 0.0 * q[0], 0.5 + 0.0 * q[1]])

    def bias_torque(self, q, qd):
        return 0.2 * qd + np.array([0.3 * np.sin(q[0]), 0.0 * q[1]])


class _PD:
    n_states = 0

    def derivative(self, t, xc, q, qd, ref):
        return np.zeros(0)

    def output(self, t, xc, q, qd, ref):
        return 40.0 * (ref[0] - q) + 8.0 * (ref[1] - qd)


@pytest.mark.parametrize(
    ("ref", "traced"),
    [
        (Step([0.5, -0.2], 0.1), True),
        (Ramp([0.5, -0.2], 0.1), True),
        (Sinusoid([0.3, 0.1], [4.0, 2.0], 0.0, [0.0, 0.2]), True),
        (PointToPoint([0.0, 0.0], [0.6, -0.4], 0.5, 0.1), True),
        (Waypoints([[0.0, 0.0], [0.6, -0.4], [0.6, -0.4], [0.0, 0.1]], [0.3, 0.2, 0.3]), True),
        (Tabulated([0.0, 0.4, 1.0], [[0.0, 0.0], [0.5, -0.3], [0.2, 0.1]], "cubic"), False),
    ],
)
def test_every_reference_traces_where_it_can_and_cvodes_matches_radau(ref, traced):
    kw = dict(output_dt=0.01, rtol=1e-9, atol=1e-11)
    q0 = ref.derivatives(0.0)[0]
    cv = simulate_robot(_Pendulum(), _PD(), ref, 1.0, q0=q0, solver=Cvodes(), **kw)
    ra = simulate_robot(_Pendulum(), _PD(), ref, 1.0, q0=q0, solver=ScipyImplicit(), **kw)
    assert cv.stats["symbolic"]["reference"] == ("traced" if traced else "callback")
    assert cv.stats["success"] and ra.stats["success"]
    np.testing.assert_array_equal(cv.t, ra.t)
    assert np.max(np.abs(cv.q - ra.q)) < 1e-6
    np.testing.assert_allclose(cv.ref, ra.ref, rtol=0, atol=1e-12)
