"""Coast-mode PWM in the simulator (LoopOptions.pwm_coast): the duty-dependent back-EMF damping
against the per-sample closed form of a first-order motor, with and without sticking friction,
between samples, and against the stiff strategy; the validation of its options."""

import numpy as np
import pytest

from servosynth.plants import FrictionElement, LinearPlant
from servosynth.verification.references import Step
from servosynth.verification.sampled import PWM_DUTY_LEVELS, LoopOptions, Stiff, simulate, simulate_batch

A, B = -28.571, 274.26  # 1/s and rad/s² per V: the micromouse gearmotor's datasheet model
KE = -A / B  # V per rad/s
VS = 7.9  # V
T = 0.2  # s


class Held:
    """The open-loop playback of a command sequence (one value per sample)."""

    def __init__(self, u):
        self.T, self.u = T, tuple(u)

    def initial_state(self, y0):
        return 0

    def step(self, k, y, r):
        return self.u[min(k, len(self.u) - 1)], k + 1


def motor(friction=0.0):
    fr = (FrictionElement("gearbox", friction, 0, np.array([B])),) if friction else ()
    return LinearPlant([[A]], [B], [1.0], friction=fr)


def closed_form(u, c, friction=0.0, into=None):
    """omega at the sample instants (``into``: that long into each interval instead): per sample
    the motor is first order with damping a_D = A (1 - c (1 - D)), D the duty on its documented
    1/PWM_DUTY_LEVELS grid; a shaft at rest stays at rest while the drive is within the friction
    level (no reversals within an interval here)."""
    w, out = 0.0, [0.0]
    for uk in u[:-1]:
        D = min(round(abs(uk) / VS * PWM_DUTY_LEVELS), PWM_DUTY_LEVELS) / PWM_DUTY_LEVELS
        a = A * (1 - c * (1 - D))
        if w == 0.0 and abs(uk) <= friction:
            out.append(0.0)
            continue
        s = np.sign(w) if w else np.sign(uk)
        w_ss = -B * (uk - friction * s) / a
        out.append(w_ss + (w - w_ss) * np.exp(a * (into or T)))
        w = w_ss + (w - w_ss) * np.exp(a * T)
    return np.array(out)


STAIR = [0.5, 2.0, 4.0, 5.5, 7.9, 6.0, 3.0, 1.5, 1.0]  # V, positive: the friction never reverses


@pytest.mark.parametrize("c", [0.0, 0.4, 0.8])
def test_coast_damping_is_the_per_sample_closed_form(c):
    loop = LoopOptions(pwm_coast=c, pwm_supply=VS) if c else None
    sol = simulate(motor(), Held(STAIR), Step(0.0), (len(STAIR) - 1) * T, loop=loop)
    assert sol.y == pytest.approx(closed_form(STAIR, c), rel=1e-12, abs=1e-12)


def test_coast_with_sticking_friction_holds_the_shaft_still_and_matches_the_closed_form():
    u = [0.4, 0.9, 1.2, 2.0, 4.0, 7.9, 3.0, 2.0]  # V; friction 1.0 V-equivalent holds the first two
    sol = simulate(
        motor(1.0), Held(u), Step(0.0), (len(u) - 1) * T, loop=LoopOptions(pwm_coast=0.8, pwm_supply=VS)
    )
    ref = closed_form(u, 0.8, friction=1.0)
    assert np.all(sol.y[:3] == 0.0)  # stuck exactly, not creeping
    assert sol.y == pytest.approx(ref, rel=1e-11, abs=1e-12)
    # full coast: the steady speed is K (Vs - F / D), the staircase's S-curve
    long = Held([2.0] * 40)
    s2 = simulate(motor(1.0), long, Step(0.0), 39 * T, loop=LoopOptions(pwm_coast=1.0, pwm_supply=VS))
    D = round(2.0 / VS * PWM_DUTY_LEVELS) / PWM_DUTY_LEVELS
    assert s2.y[-1] == pytest.approx((2.0 - 1.0) / (KE * D), rel=1e-9)  # = K (Vs - F / D) at D = 2 / Vs


@pytest.mark.slow
def test_coast_between_samples_and_with_the_stiff_strategy():
    loop = LoopOptions(pwm_coast=0.7, pwm_supply=VS)
    u = [1.2, 3.0, -2.0, -4.0, 0.0, 2.5]  # reversals: sliding both ways and a stick at u = 0
    ex = simulate(motor(0.8), Held(u), Step(0.0), 5 * T, loop=loop, output_dt=T / 8)
    st = simulate(
        motor(0.8),
        Held(u),
        Step(0.0),
        5 * T,
        loop=loop,
        output_dt=T / 8,
        solver=Stiff(rtol=1e-11, atol=1e-12),
    )
    assert ex.y == pytest.approx(st.y, rel=1e-8, abs=1e-8)
    nf = simulate(motor(), Held(STAIR), Step(0.0), 8 * T, loop=loop, output_dt=T / 4)
    quarter = closed_form(STAIR, 0.7, into=T / 4)  # a quarter sample into each interval
    assert nf.y[1::4] == pytest.approx(quarter[1:], rel=1e-12)


def test_a_repeat_run_reuses_the_duty_variants_and_gives_the_same_bits():
    loop = LoopOptions(pwm_coast=0.55, pwm_supply=VS)
    p = motor(0.3)
    a = simulate(p, Held(STAIR), Step(0.0), 8 * T, loop=loop)
    b = simulate(p, Held(STAIR), Step(0.0), 8 * T, loop=loop)
    c = simulate(motor(0.3), Held(STAIR), Step(0.0), 8 * T, loop=loop)  # an equal plant, a new object
    assert np.array_equal(a.y, b.y) and np.array_equal(a.y, c.y)
    assert a.stats.n_matrix_exponentials > 0 and b.stats.n_matrix_exponentials == 0


def test_coast_options_are_checked():
    with pytest.raises(ValueError, match="pwm_supply"):
        LoopOptions(pwm_coast=0.5)
    with pytest.raises(ValueError, match="at most 1"):
        LoopOptions(pwm_coast=1.5, pwm_supply=VS)
    loop = LoopOptions(pwm_coast=0.5, pwm_supply=VS)
    undamped = LinearPlant([[0.0, 1.0], [0.0, 0.0]], [0.0, 100.0], [1.0, 0.0])
    with pytest.raises(ValueError, match="back-EMF"):
        simulate(undamped, Held(STAIR), Step(0.0), T, loop=loop)
    with pytest.raises(ValueError, match="coast"):
        simulate_batch([motor()], Held(STAIR), Step(0.0), T, loop=loop)


def test_equal_plants_with_other_friction_names_get_their_own_variants():
    loop = LoopOptions(pwm_coast=0.5, pwm_supply=VS)
    u = [2.0, -2.0, 2.0]
    for name in ("motor", "gearbox"):
        fr = (FrictionElement(name, 0.5, 0, np.array([B])),)
        sol = simulate(LinearPlant([[A]], [B], [1.0], friction=fr), Held(u), Step(0.0), 2 * T, loop=loop)
        assert sol.events and {e.element for e in sol.events} == {name}


@pytest.mark.parametrize(
    "change, words",
    [
        ({"B": [1.0, 250.0]}, "B drives 2"),  # the input drives two states
        ({"A": [[0.0, 1.0], [0.0, 0.0]]}, "not negative"),  # no back-EMF on the driven state
        # a damped state the input drives that is not the friction's velocity (an armature current?)
        ({"A": [[-1.0, 1.0], [0.0, -12.6]], "B": [250.0, 0.0]}, "no friction element has as its velocity"),
    ],
)
def test_check_refuses_coast_on_a_plant_without_a_driven_motor_speed(change, words, example, spec_file):
    from tests.support import run_cli

    data = example("dc_motor_servo")
    data["plant"].update(change)
    data["verification"].update(pwm_coast=0.5, pwm_supply=12.0)
    p = run_cli("check", spec_file(data))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    (line,) = p.stderr.strip().splitlines()
    assert "verification.pwm_coast:" in line and words in line


@pytest.mark.slow
def test_check_says_what_the_coast_does_not_reach(example, spec_file):
    from tests.support import run_cli

    data = example("dc_motor_servo")
    data["verification"].update(pwm_coast=0.5, pwm_supply=12.0)
    p = run_cli("check", spec_file(data))
    assert p.returncode == 0 and "describing-function prediction take the current as continuous" in p.stderr
    data["verification"].update(pwm_coast=0.0)
    data["plant"]["B"] = [1.0, 250.0]
    p = run_cli("check", spec_file(data))  # a supply alone: diagnose would offer the coast, and will not
    assert (
        p.returncode == 0 and "verification.pwm_supply: diagnose will not try the bridge's coast" in p.stderr
    )
