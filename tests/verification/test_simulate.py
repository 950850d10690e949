"""Sampled-data simulator: exact integration vs tight solve_ivp, ZOH recursion, stick-slip logic
against analytic solutions, zero steady-state error of the friction-free Kim loop, friction limit
cycles of the paper's gains (L1-L3 of Table 1)."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from servosynth.plants import FrictionElement, LinearPlant, kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.verification.checks import detect_limit_cycle, saturation_time, steady_state_error
from servosynth.verification.references import Ramp, Step
from servosynth.verification.sampled import Exact, LoopOptions, Stiff, expm_small, simulate

NO_FRICTION = LoopOptions(friction=False)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
T = 0.05


def paper_gains(name: str) -> dict[str, float]:
    """Table 1 gains from the example YAML's ``paper:`` block (kim_flexible_joint.yaml once it
    exists, else kim_table1.yaml)."""
    for f in ("kim_flexible_joint.yaml", "kim_table1.yaml"):
        path = EXAMPLES / f
        if path.exists():
            paper = yaml.safe_load(path.read_text()).get("paper", {})
            if "table1" in paper:
                return {k: float(v) for k, v in paper["table1"][name]["gains"].items()}
    raise FileNotFoundError("no Kim example YAML with paper.table1")


def kim_controller(name="L1") -> DelayedOutputController:
    return DelayedOutputController.from_dict(
        DelayedOutputStructure(T, h=2, n_delays=3, n_integrators=2), paper_gains(name)
    )


def reference_loop(plant, ctrl, r, t_final, delay=0.0, lag=None, d=0.0):
    """Independent sample loop: DOP853 at rtol 1e-12 over each ZOH interval (friction-free)."""
    A, B, C = plant.A, plant.B[:, 0], plant.C[0]
    n = A.shape[0]
    Ed = plant.E_disturbance if plant.E_disturbance is not None else np.zeros(n)

    def f(t, z, u):
        dx = A @ z[:n] + B * u + Ed * d
        return np.concatenate([dx, [(C @ z[:n] - z[n]) / lag]]) if lag else dx

    z = np.zeros(n + (1 if lag else 0))
    K = int(round(t_final / T))
    xs, st, up = [], None, 0.0
    for k in range(K + 1):
        xs.append(z[:n].copy())
        y = z[n] if lag else C @ z[:n]
        st = ctrl.initial_state(y) if st is None else st
        u, st = ctrl.step(st, y, r(k * T))
        if k == K:
            break
        for a, b, uu in ((0.0, delay, up), (delay, T, u)):
            if b > a:
                z = solve_ivp(
                    f, (k * T + a, k * T + b), z, method="DOP853", rtol=1e-12, atol=1e-14, args=(uu,)
                ).y[:, -1]
        up = u
    return np.array(xs)


def test_expm_small_matches_scipy():
    from scipy.linalg import expm

    rng = np.random.default_rng(0)
    for scale in (0.01, 1.0, 30.0):
        A = rng.normal(size=(9, 9)) * scale
        assert np.allclose(expm_small(A), expm(A), rtol=1e-11, atol=1e-13 * np.abs(expm(A)).max())


@pytest.mark.parametrize("delay,lag", [(0.0, None), (0.02, None), (0.0, 0.01)])
def test_exact_matches_tight_solve_ivp_friction_free(delay, lag):
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    sol = simulate(
        plant,
        ctrl,
        Step(0.2),
        8.0,
        loop=LoopOptions(friction=False, computational_delay=delay, sensor_lag=lag),
    )
    ref = reference_loop(plant, ctrl, Step(0.2), 8.0, delay=delay, lag=lag)
    scale = np.abs(ref).max(axis=0)
    assert np.max(np.abs(sol.x - ref) / scale) < 1e-9
    assert sol.stats.solver == "exact" and sol.stats.n_friction_events == 0


def test_friction_free_zoh_equals_discrete_recursion():
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    sol = simulate(plant, ctrl, Step(0.2), 20.0, loop=NO_FRICTION)
    Phi, Gamma = plant.discretize(T)
    x = np.zeros(4)
    for k in range(sol.t.size - 1):
        x = Phi @ x + Gamma[:, 0] * sol.u[k]
        assert np.allclose(sol.x[k + 1], x, rtol=1e-12, atol=1e-13)


def test_output_grid_is_exact_between_samples():
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    coarse = simulate(plant, ctrl, Step(0.2), 6.0)
    fine = simulate(plant, ctrl, Step(0.2), 6.0, output_dt=T / 10)
    assert np.allclose(fine.x[::10], coarse.x, rtol=0, atol=1e-12)
    # stuck intervals on the fine grid: the stuck velocity is exactly 0 there
    for i, e in enumerate(plant.friction):
        assert np.all(fine.x[fine.stuck[:, i], e.velocity_index] == 0.0)


# ---- stick-slip on a single body with Coulomb friction ------------------------------------------


class OpenLoop:
    """Feeds the reference straight to the actuator: u(k) = r(kT)."""

    T = 0.1

    def initial_state(self, y0):
        return None

    def step(self, state, y, r):
        return float(r), None


def body(m=2.0, F=0.5):
    """Mass m (kg·m²) with position x1, velocity x2 and Coulomb friction level F (N·m)."""
    col = np.array([0.0, 1.0 / m])
    return LinearPlant(
        np.array([[0.0, 1.0], [0.0, 0.0]]),
        col,
        np.array([1.0, 0.0]),
        friction=(FrictionElement("body", F, 1, col),),
        E_disturbance=col,
    )


def test_stuck_body_stays_stuck_under_small_torque():
    sol = simulate(
        body(), OpenLoop(), Step(0.3), 5.0, loop=LoopOptions(disturbance=0.15), x0=[0.7, 0.0], output_dt=0.01
    )
    assert np.all(sol.x[:, 1] == 0.0)  # exactly
    assert np.all(sol.x[:, 0] == 0.7)
    assert sol.stats.n_friction_events == 0 and sol.stuck.all()


def test_breakaway_under_ramped_torque_at_the_friction_level():
    m, F, c = 2.0, 0.5, 0.2  # torque c t reaches F at t_b = 2.5 s
    sol = simulate(
        body(m, F), OpenLoop(), Step(0.0), 6.0, loop=LoopOptions(disturbance=Ramp(c)), output_dt=0.05
    )
    tb = F / c
    (ev,) = sol.events
    assert ev.kind == "breakaway" and ev.t == pytest.approx(tb, abs=1e-12)
    s = np.clip(sol.t - tb, 0, None)
    assert np.allclose(sol.x[:, 1], c * s**2 / (2 * m), rtol=0, atol=1e-12)
    assert np.allclose(sol.x[:, 0], c * s**3 / (6 * m), rtol=0, atol=1e-12)
    assert np.all(sol.x[sol.t < tb, 1] == 0.0)


def test_sliding_body_stops_and_stays_stopped():
    m, F, v0 = 2.0, 0.5, 1.5
    sol = simulate(body(m, F), OpenLoop(), Step(0.1), 10.0, x0=[0.0, v0], output_dt=0.05)
    # u = 0.1 N·m pushes forward: deceleration (F - 0.1)/m while sliding; u < F holds it at rest
    ts = m * v0 / (F - 0.1)
    assert ts < 10.0
    (ev,) = sol.events
    assert ev.kind == "stick" and ev.t == pytest.approx(ts, abs=1e-12)
    a = (F - 0.1) / m
    s = np.minimum(sol.t, ts)
    assert np.allclose(sol.x[:, 1], v0 - a * s, rtol=0, atol=1e-12)
    assert np.allclose(sol.x[:, 0], v0 * s - a * s**2 / 2, rtol=0, atol=1e-12)
    after = sol.t > ts
    assert np.all(sol.x[after, 1] == 0.0) and np.ptp(sol.x[after, 0]) <= 1e-15


def test_reversal_when_torque_exceeds_friction():
    m, F = 1.0, 0.5
    # moving forward, pushed back by 1.2 N·m > F: stops at v0 m/(1.2+F), then slides backwards
    sol = simulate(body(m, F), OpenLoop(), Step(-1.2), 3.0, x0=[0.0, 1.0], output_dt=0.01)
    kinds = [e.kind for e in sol.events]
    assert kinds == ["reversal"]
    assert sol.events[0].t == pytest.approx(1.0 / 1.7, abs=1e-12)
    assert sol.x[-1, 1] == pytest.approx(-(1.2 - F) * (3.0 - 1.0 / 1.7), abs=1e-12)


def test_kim_friction_exact_matches_stiff_event_reference():
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    ex = simulate(plant, ctrl, Step(0.2), 8.0)
    ref = simulate(plant, ctrl, Step(0.2), 8.0, solver=Stiff(rtol=1e-10, atol=1e-13, method="DOP853"))
    assert ex.stats.n_friction_events > 10
    assert [(e.element, e.kind) for e in ex.events] == [(e.element, e.kind) for e in ref.events]
    assert max(abs(a.t - b.t) for a, b in zip(ex.events, ref.events, strict=True)) < 1e-8
    assert np.max(np.abs(ex.x - ref.x) / np.abs(ref.x).max(axis=0)) < 1e-8


def test_stiff_with_callable_disturbance_matches_exact_constant():
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    ex = simulate(plant, ctrl, Step(0.2), 3.0, loop=LoopOptions(disturbance=0.05))
    st = simulate(plant, ctrl, Step(0.2), 3.0, loop=LoopOptions(disturbance=lambda t: 0.05))
    assert st.stats.solver.startswith("stiff")
    assert np.max(np.abs(ex.y - st.y)) < 1e-6
    with pytest.raises(ValueError):
        simulate(plant, ctrl, Step(0.2), 1.0, loop=LoopOptions(disturbance=lambda t: 0.05), solver=Exact())


# ---- steady-state behaviour of the Kim loop --------------------------------------------------


def closed_loop_spectral_radius(plant, ctrl):
    """Spectral radius of the friction-free sampled loop (plant ZOH + controller state)."""
    Phi, Gamma = plant.discretize(T)
    n, s = 4, ctrl.initial_state(0.0).size
    # columns of the closed-loop map by feeding unit states through one sample
    M = np.zeros((n + s, n + s))
    for j in range(n + s):
        v = np.zeros(n + s)
        v[j] = 1.0
        x, st = v[:n], v[n:]
        u, st2 = ctrl.step(st, float(plant.C[0] @ x), 0.0)
        M[:, j] = np.concatenate([Phi @ x + Gamma[:, 0] * u, st2])
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def test_zero_ramp_error_without_friction():
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    rho = closed_loop_spectral_radius(plant, ctrl)
    assert rho < 1
    sol = simulate(plant, ctrl, Ramp(0.05), 60.0, loop=NO_FRICTION)
    e = steady_state_error(sol, tail=0.1)
    # the error decays like rho^k; 1e-9 V is far below its initial size (~0.05 V)
    assert e.max_abs < 1e-9


@pytest.mark.parametrize("dist", [0.1, Ramp(0.02)])
def test_zero_step_error_under_constant_and_ramp_disturbance(dist):
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    sol = simulate(plant, ctrl, Step(0.2), 60.0, loop=LoopOptions(friction=False, disturbance=dist))
    assert steady_state_error(sol, tail=0.1).max_abs < 1e-9


class _Limited:
    """The Kim controller with its command quantised then clipped by the controller itself."""

    def __init__(self, ctrl, limit, step):
        self.ctrl, self.limit, self.q, self.T = ctrl, limit, step, ctrl.T

    def initial_state(self, y0):
        return self.ctrl.initial_state(y0)

    def step(self, state, y, r):
        u, state = self.ctrl.step(state, y, r)
        return min(max(np.round(u / self.q) * self.q, -self.limit), self.limit), state


def test_actuator_saturation_and_dac_quantisation():
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    sol = simulate(plant, ctrl, Step(0.2), 5.0, loop=LoopOptions(saturation=0.3, dac_step=0.01))
    # the same limits applied inside the controller give the same loop, bit for bit (the Kim
    # controller's state does not depend on its own command)
    ref = simulate(plant, _Limited(ctrl, 0.3, 0.01), Step(0.2), 5.0)
    np.testing.assert_array_equal(sol.x, ref.x)
    np.testing.assert_array_equal(sol.u, ref.u)
    assert np.max(np.abs(sol.u)) == 0.3 and np.max(np.abs(sol.u_command)) > 1.5  # the integrators wind up
    q = sol.u / 0.01
    assert np.allclose(q[np.abs(sol.u) < 0.3], np.round(q[np.abs(sol.u) < 0.3]), atol=1e-9)
    st = saturation_time(sol, 0.3)
    assert st.n_samples == 87 and st.seconds == pytest.approx(87 * T, rel=1e-12)  # 4 of the first 4.35 s


def test_zero_friction_level_is_no_friction():
    """A Coulomb element of level 0 exerts no torque: the loop equals the one without the element
    (it used to divide by the level in the stick test)."""
    p, ctrl = kim_flexible_joint(F=0.0), kim_controller("L1")
    motor_only = LinearPlant(p.A, p.B, p.C, friction=p.friction[:1], E_disturbance=p.E_disturbance)
    a = simulate(p, ctrl, Step(0.2), 20.0)
    b = simulate(motor_only, ctrl, Step(0.2), 20.0)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.friction_names == ("motor",) and a.stats.n_friction_events == b.stats.n_friction_events > 0
    # a free body: no friction torque, so it keeps its speed
    free = simulate(body(F=0.0), OpenLoop(), Step(0.0), 2.0, x0=[0.0, 1.5], output_dt=0.1)
    assert np.allclose(free.x[:, 1], 1.5, rtol=0, atol=1e-15) and not free.events


# The friction hunt of Table 1's gains as `verify` measures it (0.2 V step, 60 s, last 30 % of the
# run): half peak-to-peak amplitude (V), crossing frequency (rad/s), fraction of the tail with the
# motor stuck. Exact and a DOP853 run at rtol 1e-10 agree on the first two to 1e-11 (relative); 1e-6
# leaves room for round-off on other machines. examples/kim_flexible_joint.md prints them (test_notes).
KIM_HUNT = {
    "L1": (0.01911467, 1.1022477, 234 / 361),
    "L2": (0.00959820, 0.8439632, 252 / 361),
    "L3": (0.00516672, 0.6371135, 311 / 361),
}


@pytest.mark.parametrize("name", list(KIM_HUNT))
def test_kim_friction_loop_hunts_in_a_stick_slip_limit_cycle(name):
    """With both frictions every Table 1 design hunts: the integrators cannot rest at a nonzero
    error, and sticking friction keeps them from reaching zero, so the joint sticks, winds up,
    breaks away and overshoots, forever."""
    plant, ctrl = kim_flexible_joint(), kim_controller(name)
    sol = simulate(plant, ctrl, Step(0.2), 60.0)
    lc = detect_limit_cycle(sol.t, sol.y)
    amplitude, omega, stuck = KIM_HUNT[name]
    assert lc.present and lc.decay_ratio == pytest.approx(1.0, abs=0.01)
    assert lc.amplitude == pytest.approx(amplitude, rel=1e-6)
    assert lc.omega == pytest.approx(omega, rel=1e-6)
    tail = sol.t >= lc.tail_start
    assert tail.sum() == 361 and sol.stuck[tail, 0].mean() == pytest.approx(stuck, abs=1e-9)  # motor
    assert sum(e.t >= lc.tail_start for e in sol.events) >= 4 * lc.n_crossings  # stick + breakaway
    assert abs(sol.y[-1] - 0.2) > 1e-3


def test_kim_motor_friction_alone_lets_L3_rest_but_not_L1():
    """The describing function's own assumption (motor friction only): the paper's L3 settles to
    zero error, as the paper measured on the joint, while eq (11) still hunts."""
    p = kim_flexible_joint()
    motor_only = LinearPlant(p.A, p.B, p.C, friction=p.friction[:1], E_disturbance=p.E_disturbance)
    l3 = simulate(motor_only, kim_controller("L3"), Step(0.2), 60.0)
    assert abs(l3.y[-1] - 0.2) < 1e-12 and l3.stuck[-1, 0]
    assert not detect_limit_cycle(l3.t, l3.y).present
    # micro stick-slips go on while the error decays geometrically (about 1e-9 V at 30 s)
    assert 1e-10 < abs(l3.y[600] - 0.2) < 1e-8
    l1_sol = simulate(motor_only, kim_controller("L1"), Step(0.2), 60.0)
    l1 = detect_limit_cycle(l1_sol.t, l1_sol.y)
    assert l1.present and l1.amplitude == pytest.approx(0.01689418, rel=1e-6)


def test_ramp_with_friction_tracks_with_zero_error():
    """Once the joint slides in one direction for good, Coulomb friction is a constant torque,
    which the two integrators reject: the ramp error goes to zero (the paper's Fig. 4(b))."""
    plant, ctrl = kim_flexible_joint(), kim_controller("L1")
    sol = simulate(plant, ctrl, Ramp(0.05), 60.0)
    last_event = max(e.t for e in sol.events)
    assert last_event < 30.0
    assert np.all(sol.x[sol.t > last_event, 1] > 0) and np.all(sol.x[sol.t > last_event, 3] > 0)
    assert steady_state_error(sol, tail=0.3).max_abs < 1e-9
