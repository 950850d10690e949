"""The PWM bench rig (benchrigs/pwm.py) against closed forms: the averaged model where it is exact,
the coast-mode average and its inductance correction, true sticking, the exact phase solution against
a tight numerical integration (events included), and the record convention of open-loop data.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from benchrigs import pwm as bp


def _steady_speed(motor: bp.Motor, count: int, hold: float | None = None) -> float:
    """The mean speed over the last window of one long hold from rest (ideal angle sensor), rad/s.

    The default hold is 15 time constants of the approach: tau_m in brake mode, but tau_m / D in coast
    mode, where the back-EMF only damps the shaft while the bridge conducts."""
    if hold is None:
        hold = 15 * motor.tau_m / (abs(count) / 255.0 if motor.decay == "fast" else 1.0)
    return float(bp.record([count], motor=motor, hold=hold, window=0.05, cpr=None).y[-1])


def discontinuous_speed(motor: bp.Motor, count: int) -> float:
    """Fast decay, current discontinuous, speed frozen over a period (b = 0): the speed at which the
    mean current of one period is F / Kt, rad/s (count > 0).

    Each period the current rises from 0 towards ``I = (Vs - Ke w) / R`` for ``t_on = D Tp`` to
    ``i_p``, then freewheels against the supply (``v = -Vs``) towards ``-a = -(Vs + Ke w) / R`` and
    stops after ``tau_e ln(1 + i_p / a)``; the period's charge is ``I t_on - tau_e a ln(1 + i_p / a)``.
    """
    m = motor
    D, Tp, tau = count / 255.0, m.period, m.tau_e
    t_on = D * Tp

    def excess(w):
        current, a = (m.Vs - m.Ke * w) / m.R, (m.Vs + m.Ke * w) / m.R
        i_p = current * -math.expm1(-t_on / tau)
        assert tau * math.log1p(i_p / a) < Tp - t_on  # the current does stop within the period
        return (current * t_on - tau * a * math.log1p(i_p / a)) / Tp - m.F / m.Kt

    return brentq(excess, 0.0, m.Vs / m.Ke, xtol=1e-14)


def test_slow_decay_without_friction_runs_at_the_averaged_speed():
    """Brake mode, F = 0, b = 0: over whole periods of the periodic steady state mean(L i') = 0 and
    mean(J w') = Kt mean(i) = 0, so mean(v) = Ke mean(w): w = D Vs / Ke exactly, ripple or not.
    Left: the start transient, e^{-hold / tau_m} ~ 1e-6 after 0.5 s (the brief asked for 0.5 %)."""
    motor = bp.Motor(f_pwm=20_000.0, decay="slow", friction_v=0.0)
    for count in (100, -180):
        assert _steady_speed(motor, count, hold=0.5) == pytest.approx(
            bp.averaged_speed(motor, count), rel=1e-5
        )


def test_slow_decay_with_friction_is_the_averaged_model_minus_the_friction_voltage():
    """The same balance with friction while the shaft slides: mean(Kt i) = F, w = (D Vs - F_V) / Ke,
    at the default 1 kHz and L, where the current ripple is large."""
    motor = bp.Motor(decay="slow")
    for count in (100, 200):
        want = (count / 255.0 * motor.Vs - motor.friction_v) / motor.Ke
        assert _steady_speed(motor, count) == pytest.approx(want, rel=1e-5)


@pytest.mark.parametrize("count", [60, 128, 200])
def test_fast_decay_with_a_small_inductance_runs_near_the_coast_average(count):
    """Coast mode, 1 kHz, L = 50 uH (tau_e = 3.1 us << Tp): the current stops each period, so the
    back-EMF only acts while the bridge conducts and w -> (Vs - F_V / D) / Ke as L -> 0.

    The finite L loses charge each period (the rise lags; the decay against -Vs returns less than the
    lag): ``tau_e a ln(1 + i_p / a) <= tau_e I``, so ``(Vs - F_V / (D - tau_e / Tp)) / Ke <= w <= coast``,
    a bracket of about F_V tau_e f / (Ke D^2) (3 %, 0.3 %, 0.1 % of w at these counts), which the
    rig nearly fills (2.5 %, 0.28 %, 0.1 % below the coast average: with i_p << a the decay gives back
    almost nothing of the rise's lag). Inside it the
    period's exact charge balance at frozen speed (:func:`discontinuous_speed`) holds to 2e-4 (1e-5
    from count 100 up): what is left is the speed ripple within a period, ~F Tp / J = 0.36 rad/s,
    which with a rectangular current pulse averages out to second order."""
    motor = bp.Motor(L=50e-6)
    w = _steady_speed(motor, count)
    D, ke = count / 255.0, motor.Ke
    coast = bp.coast_speed(motor, count)
    lower = (motor.Vs - motor.friction_v / (D - motor.tau_e * motor.f_pwm)) / ke
    assert lower < w < coast
    assert w == pytest.approx(discontinuous_speed(motor, count), rel=2e-4 if count < 100 else 5e-5)


def test_fast_decay_at_the_default_inductance_follows_the_periodic_charge_balance():
    """The default motor (tau_e = 0.125 ms, an eighth of the period) where its current is discontinuous:
    10 % below the coast average, on the frozen-speed charge balance to 0.2 %. The rest is the speed
    ripple (the current pulse is no longer rectangular, so the ripple's correlation with it is first
    order): with ten times the inertia it is ten times smaller."""
    motor = bp.Motor()
    for count in (100, 150):
        w = _steady_speed(motor, count)
        assert w < 0.92 * bp.coast_speed(motor, count)
        assert w == pytest.approx(discontinuous_speed(motor, count), rel=2e-3)
    heavy = bp.Motor(tau_m=10 * motor.tau_m)
    w = _steady_speed(heavy, 150)
    assert w == pytest.approx(discontinuous_speed(heavy, 150), rel=1e-4)
    assert abs(w / discontinuous_speed(heavy, 150) - 1) < 0.15 * abs(
        _steady_speed(motor, 150) / discontinuous_speed(motor, 150) - 1
    )


def test_a_torque_below_the_friction_level_holds_the_shaft_exactly():
    """Brake mode at 20 kHz, count 30: mean torque Kt D Vs / R = 0.73 F and the current ripple small,
    so the peak current stays below F / Kt: not one breakaway, w and the angle exactly 0 (no creep).
    At 1 kHz the same count has the same mean torque but its peak current (tau_e = Tp / 8) passes
    F / Kt each period: it breaks away, slides and sticks again every period, and creeps."""
    count, D = 30, 30 / 255.0
    for f_pwm, stays in ((20_000.0, True), (1000.0, False)):
        motor = bp.Motor(f_pwm=f_pwm, decay="slow")
        assert motor.Kt * D * motor.Vs / motor.R < 0.75 * motor.F
        x = motor.period / motor.tau_e  # the periodic current with the shaft held, its peak:
        peak = motor.Vs / motor.R * -math.expm1(-D * x) / -math.expm1(-x)
        assert (motor.Kt * peak < motor.F) is stays
        rig = bp.Rig(motor)
        angles = rig.hold(count, 0.0, 0.2, marks=(0.1, 0.2))
        if stays:
            assert rig.events["breakaway"] == 0 and rig.stuck
            assert rig.w == 0.0 and rig.th == 0.0 and angles == [0.0, 0.0]
            assert rig.i > 0  # the armature carries current all along: friction holds it
        else:
            assert rig.events["breakaway"] == rig.events["stop"] > 150  # about once a period
            assert 0 < angles[1] - angles[0] < 0.05  # rad in 0.1 s: creep, far below sliding speeds
    rec = bp.record([count] * 3, motor=bp.Motor(f_pwm=20_000.0, decay="slow"), hold=0.1, cpr=None)
    assert np.all(rec.y == 0.0)


def _ode(motor: bp.Motor, v: float, tau: float):
    m = motor

    def f(t, x):
        i, w, _ = x
        return [(v - m.R * i - m.Ke * w) / m.L, (m.Kt * i - m.b * w - tau) / m.J, w]

    return f


def _ivp(fun, x0, t1, **kw):
    return solve_ivp(fun, (0.0, t1), x0, method="DOP853", rtol=1e-12, atol=1e-15, **kw)


@pytest.mark.parametrize(
    "L, b",
    [(2e-3, 0.0), (0.14, 0.0), (1.0, 0.0), (2e-3, 2e-5)],
    ids=["default, overdamped", "critically damped", "underdamped", "viscous friction"],
)
def test_one_on_phase_matches_a_tight_numerical_integration(L, b):
    """A sliding on-phase of 0.7 ms from a state with current and speed, against DOP853 at rtol 1e-12
    of the same ODE: 1e-9 relative in i, w and the angle. L = 0.14 H puts tau_e at tau_m / 4 (equal
    eigenvalues), L = 1 H makes them complex: each branch of the closed-form exponential."""
    motor = bp.Motor(L=L, b=b)
    rig = bp.Rig(motor)
    rig.i, rig.w, rig.th, rig.stuck, rig.s = 0.1, 30.0, 2.0, False, 1
    h = 0.7e-3
    rig.phase(True, motor.Vs, h)
    assert not any(rig.events.values())
    ref = _ivp(_ode(motor, motor.Vs, motor.F), [0.1, 30.0, 2.0], h).y[:, -1]
    assert rig.i == pytest.approx(ref[0], rel=1e-9)
    assert rig.w == pytest.approx(ref[1], rel=1e-9)
    assert rig.th == pytest.approx(ref[2], rel=1e-9)


def test_the_events_match_a_tight_numerical_integration_with_terminal_events():
    """The event paths against DOP853 with its own terminal events: a coast off-phase whose current
    dies (diodes block, then the shaft coasts at i = 0 against F), and a brake off-phase in which the
    shaft stops and sticks (then the current decays with w held at exactly 0)."""
    motor = bp.Motor()
    m = motor

    def zero(j):
        def ev(t, x):
            return x[j]

        ev.terminal = True
        return ev

    # coast: i 0.2 A freewheels against -Vs until i = 0, then J w' = -F with i = 0
    rig = bp.Rig(motor)
    rig.i, rig.w, rig.th, rig.stuck, rig.s = 0.2, 30.0, 1.0, False, 1
    rig.phase(False, m.Vs, 0.6e-3)
    assert rig.events == dict(breakaway=0, stop=0, reversal=0, current_zero=1) and rig.i == 0.0
    a = _ivp(_ode(motor, -m.Vs, m.F), [0.2, 30.0, 1.0], 0.6e-3, events=zero(0))
    t_z, (_, w_z, th_z) = a.t_events[0][0], a.y_events[0][0]
    t_rest = 0.6e-3 - t_z
    assert rig.w == pytest.approx(w_z - m.F / m.J * t_rest, rel=1e-9)
    assert rig.th == pytest.approx(th_z + w_z * t_rest - 0.5 * m.F / m.J * t_rest**2, rel=1e-9)

    # brake: slow shaft, stops at w = 0 within 5 ms and sticks (|Kt i| <= F there)
    motor = bp.Motor(decay="slow")
    rig = bp.Rig(motor)
    rig.i, rig.w, rig.th, rig.stuck, rig.s = 0.0, 0.5, 0.0, False, 1
    rig.phase(False, m.Vs, 5e-3)
    assert rig.events["stop"] == 1 and rig.stuck and rig.w == 0.0
    a = _ivp(_ode(motor, 0.0, m.F), [0.0, 0.5, 0.0], 5e-3, events=zero(1))
    t_s, (i_s, _, th_s) = a.t_events[0][0], a.y_events[0][0]
    assert abs(m.Kt * i_s) < m.F
    assert rig.th == pytest.approx(th_s, rel=1e-9)
    assert rig.i == pytest.approx(i_s * math.exp(-(5e-3 - t_s) / m.tau_e), rel=1e-9, abs=1e-15)


def test_the_record_follows_the_open_loop_convention(tmp_path):
    """Rows at t_k = k T; u_k = count_k / 255 Vs held over [t_k, t_k+1) (the last row repeats it);
    y_0 = 0 at rest; y_k+1 is the speed at the end of hold k, i.e. the one u_k produced, as whole
    encoder counts over the window."""
    motor = bp.Motor()
    counts = [0, 200, 200, -120, 0]
    hold, window, cpr = 0.2, 0.05, bp.POLOLU_CPR
    rec = bp.record(counts, motor=motor, hold=hold, window=window, cpr=cpr, seed=3)
    assert rec.t.size == rec.u.size == rec.y.size == len(counts) + 1
    assert np.allclose(rec.t, np.arange(len(counts) + 1) * hold, rtol=0, atol=1e-15)
    assert np.array_equal(rec.u, np.array(counts + counts[-1:]) / 255.0 * motor.Vs)
    q = 2 * np.pi / (cpr * window)  # rad/s per count
    assert np.allclose(rec.y / q, np.round(rec.y / q), rtol=0, atol=1e-9)
    assert rec.y[0] == 0.0 and rec.y[1] == 0.0  # at rest, and after count 0
    ideal = bp.record(counts, motor=motor, hold=hold, window=window, cpr=None)
    assert np.all(np.abs(rec.y - ideal.y) <= q)
    assert ideal.y[2] == pytest.approx(_steady_speed(motor, 200, hold), rel=1e-12)  # one row later
    assert ideal.y[2] > 30 and ideal.y[3] > ideal.y[2] and ideal.y[4] < -10  # still rising at 200
    noisy = bp.record(counts, motor=motor, hold=hold, window=window, cpr=None, speed_noise=0.5, seed=1)
    assert 0.1 < np.std(noisy.y - ideal.y) < 1.5

    path = tmp_path / "run.csv"
    rec.write_csv(path)
    assert path.read_text().splitlines()[0] == "t,u,y"
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.array_equal(back, np.column_stack([rec.t, rec.u, rec.y]))
