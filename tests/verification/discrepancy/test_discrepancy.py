"""The discrepancy workflow on records it did not make.

Every "measured" run comes from benchrigs/joint.py: the loop simulated by its own stick-slip code,
with sensor noise and an ADC step inside the loop (through the controller), the command logged
before the amplifier (saturation, dead band after the log point), jittered recorder time stamps,
recorder noise and quantum on y and u. The workflow sees only the spec and the record. Plants: Kim's
flexible joint under the gains of eq (11) (also with gear backlash in the joint), a user's linear
DC-motor servo (examples/dc_motor_servo.yaml) and a user's two-mass drive measured at the load with
friction on both masses (examples/two_mass_drive.yaml), each under its synthesised gains.
"""

import json

import numpy as np
import pytest

from benchrigs import joint as br
from servosynth import methods
from servosynth.plants.linear import rest_state
from servosynth.plants.parameters import Role
from servosynth.spec import load_spec
from servosynth.verification.discrepancy import Model, check_record, diagnose, from_arrays
from servosynth.verification.discrepancy.command import command_log, lattice_step
from servosynth.verification.discrepancy.data import DataError
from servosynth.verification.discrepancy.effects import MODULES, Context, all_candidates, apply_all
from servosynth.verification.discrepancy.fit import Scale, effective_n, significant
from servosynth.verification.discrepancy.model import amplifier, plant_replay
from servosynth.verification.discrepancy.workflow import model_from_spec

KIM_TF = 12.0  # s: two reference steps, enough for every case (the README table uses 20 s)
_CACHE: dict = {}


def case(name):
    if name not in _CACHE:
        tf = KIM_TF if name.startswith("kim") else None
        spec_path, gains_path, rec, truth = br.make_case(name, t_final=tf)
        spec = load_spec(spec_path)
        ctl = methods.get(spec.method.kind).controller(spec, json.loads(gains_path.read_text())["gains"])
        _CACHE[name] = (spec, ctl, rec, truth)
    return _CACHE[name]


def _value(fit):
    return fit.value


# fitted value against the truth: a delay by its own interval (it is measured, not fitted), the rest
# within 3 %
def _close(effect, fitted, true):
    if effect == "delay":
        return abs(fitted - true) < 2e-4
    return abs(fitted - true) <= 0.03 * abs(true)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(br.CASES))
def test_default_diagnosis_names_exactly_the_hidden_effects(name):
    spec, ctl, rec, truth = case(name)
    d = diagnose(spec, ctl, from_arrays(rec.t, rec.y, rec.r, rec.u))
    print(f"\n{name}: {d.verdict} [{d.wall_time_s:.1f} s, {d.n_simulations} replays]")
    assert d.replay == "split"
    assert set(d.names) == (set(truth) or {"none"}), d.verdict
    for f in d.missing_effects:
        true = truth[f.effect]
        assert _close(f.effect, f.value, true), (f.effect, f.value, true)
        lo, hi = f.interval
        assert lo <= f.value <= hi
    floor = d.measurement["replay_floor"]
    assert d.rms_after <= 1.15 * floor, (d.rms_after, floor)  # at the noise floor
    # the data's own noise estimate: recorder noise and quantum
    rec_noise = {"kim": br.KIM_RECORD, "dc": br.DC_RECORD, "two": br.TWO_RECORD}[name.split("/")[0]][
        "rec_noise"
    ]
    assert d.noise_floor == pytest.approx(rec_noise, rel=0.15)
    if truth:
        assert d.rms_before > 2 * d.noise_floor  # the effect was visible at all


@pytest.mark.slow
def test_look_alikes_are_reported_with_an_experiment():
    spec, ctl, rec, _ = case("kim/load_torque")
    d = diagnose(
        spec,
        ctl,
        from_arrays(rec.t, rec.y, rec.r, rec.u),
        effects=["constant_disturbance", "command_offset", "inertia_scale"],
    )
    assert d.names == ("constant_disturbance",)
    (a,) = d.ambiguous
    assert set(a.effects) == {"constant_disturbance[load side]", "command_offset[amplifier input]"}
    assert "amplifier limit" in a.separate_by
    # the record cannot tell them apart, so the name comes from the stated rule, not from the data
    assert a.rule.startswith("named by the ranking rule") and "constant_disturbance > " in a.rule
    assert a.n_parting == 0 and "part nowhere in this record" in d.verdict and a.rule in d.verdict
    out = d.as_dict()
    assert out["ambiguous"][0]["effects"] == list(a.effects)
    assert out["ambiguous"][0]["decided_by"] == "ranking rule"
    assert out["missing_effects"][0]["found_by"] == "plant replay"


def _dc_open_loop(bench: dict, bearing_friction: float | None = None, tf: float = 3.0):
    """The DC motor driven open loop by a slow 1.2 V sine (reversals through the dead band)."""
    sec = __import__("yaml").safe_load(br.DC_SPEC.read_text())["plant"]
    if bearing_friction is not None:
        sec["friction"][0]["level"] = bearing_friction
    ref = lambda t: 1.2 * np.sin(np.pi * np.asarray(t, float))  # noqa: E731
    rec = br.run(
        br.linear_plant(sec), br.OpenLoop(0.005), br.Bench(**br.DC_BENCH, **bench), ref, tf, **br.DC_RECORD
    )
    return from_arrays(rec.t, rec.y, None, rec.u)


@pytest.mark.slow
@pytest.mark.parametrize(
    "bench, friction, named, value",
    [({"dead_band": (0.3, 0.3)}, None, "dead_zone", 0.3), ({}, 0.0095, "coulomb_friction", 0.0095)],
    ids=["dead_band", "motor_friction"],
)
def test_the_record_chooses_between_dead_band_and_friction(bench, friction, named, value):
    """A dead band acts on the command, friction on the velocity: on a record that coasts through the
    dead band while moving, they part, and the data (not the ranking rule) names the right one."""
    spec = load_spec(br.DC_SPEC)
    d = diagnose(spec, None, _dc_open_loop(bench, friction), effects=["dead_zone", "coulomb_friction"])
    assert d.names == (named,) and not d.ambiguous, d.verdict
    assert d.missing_effects[0].value == pytest.approx(value, rel=0.01)
    first, second = d.candidates[:2]
    assert second.rms > 50 * first.rms  # the look-alike is far off on this record


def test_inertia_and_stiffness_are_separated_by_the_load_resonance():
    from servosynth.verification.discrepancy.fit import Fit
    from servosynth.verification.discrepancy.separate import separating_experiment

    spec, *_ = case("kim/none")
    m = model_from_spec(spec)
    ctx = Context(m, 0.05, 0.5, np.ones(4))
    c = {x.key: x for x in all_candidates(ctx, ["inertia_scale", "stiffness_scale"])}
    ci = next(v for k, v in c.items() if "load" in k)
    cs = c["stiffness_scale[joint (Ks = 200 N·m/rad)]"]
    fi = Fit(ci, 0.6, 0, 0, 1, 0, False, 0, "")
    fs = Fit(cs, 1 / 0.6, 0, 0, 1, 0, False, 0, "")
    text = separating_experiment(m, fi, fs)
    w = float(text.split("near ")[1].split(" rad/s")[0])
    # the two models share the spring-load ratio Ks/J but not the load resonance of the whole joint
    assert 5 < w < 100, text


def test_timing_of_the_logged_command_gives_the_delay():
    T, K = 0.05, 200
    rng = np.random.default_rng(3)
    t = np.arange(0, K * T, 0.004) + rng.uniform(-0.001, 0.001, int(np.ceil(K * T / 0.004)))
    t[0] = 0.0
    levels = np.round(rng.normal(0, 1, K + 2), 3)
    u = levels[np.floor((t - 0.0137) / T).astype(int) + 1]
    log = command_log(t, u, T, K)
    assert log.delay == pytest.approx(0.0137, abs=2e-4)
    lo, hi = log.delay_interval
    assert lo <= 0.0137 <= hi and hi - lo < 1e-3
    np.testing.assert_array_equal(log.held[:-1], levels[1 : K + 1])  # sample k holds level k + 1
    assert lattice_step(u) == pytest.approx(1e-3)


def test_scales_round_trip_and_resolve_small_values():
    from servosynth.verification.discrepancy.effects import Candidate

    for kind, b in [("linear", (0, 2)), ("log", (0.25, 4)), ("log0", (0, 10)), ("symlog", (-5, 5))]:
        sc = Scale(Candidate("x", "x", "", b, 0.0 if kind != "log" else 1.0, scale=kind))
        for s in (0.0, 0.13, 0.5, 0.97, 1.0):
            assert sc.to(sc.back(s)) == pytest.approx(s, abs=1e-12)
        if kind in ("log0", "symlog"):
            assert abs(sc.back(sc.to(0.0) + 0.05)) < 0.01 * sc.H  # a grid step near 0 is small


def test_effective_sample_size_and_gate():
    rng = np.random.default_rng(0)
    white = rng.standard_normal(4000)
    assert effective_n(white) == pytest.approx(4000, rel=0.1)
    ar = np.zeros(4000)
    for k in range(1, 4000):
        ar[k] = 0.95 * ar[k - 1] + white[k]
    assert effective_n(ar) < 150
    # the same 1 % RSS drop: significant on white residuals, not on strongly coloured ones
    assert significant(1.0, 0.99, effective_n(white)) and not significant(1.0, 0.99, effective_n(ar))


def test_rest_state_holds_the_load_torque_without_friction():
    spec, *_ = case("kim/none")
    m = model_from_spec(spec).changed(disturbance=0.25)
    p = m.build()
    # the command that holds 0.25 N·m at rest, through the motor and the gear (it pushes the other way)
    u0 = -0.25 / (436.7 * 6 * 0.0388 / 8.19)
    x = rest_state(p, 0.0, u0, 0.25)
    f = p.A @ x + p.B[:, 0] * u0 + p.E_disturbance * 0.25
    assert np.abs(f).max() < 1e-9 and x[0] == pytest.approx(0.0, abs=1e-12)


def test_amplifier_chain_order():
    u = np.array([0.0, 0.5, 1.0, 0.2, -1.0])
    loop = {"command_offset": 0.1, "dead_zone": 0.3, "saturation": 0.5}
    np.testing.assert_allclose(amplifier(loop, u, 0.05), [0.0, 0.3, 0.5, 0.0, -0.5], atol=1e-15)
    np.testing.assert_allclose(
        amplifier({"backlash": 0.4}, np.array([0.0, 0.3, 0.1, -0.3]), 0.05), [0, 0.1, 0.1, -0.1]
    )


def test_plant_parameters_by_role_for_both_plants():
    kim = load_spec(br.KIM_SPEC).plant
    roles = {p.name: p.role for p in kim.parameters()}
    assert roles["J"] == Role.INERTIA and roles["Ks"] == Role.STIFFNESS and roles["Fm"] == Role.COULOMB
    assert kim.with_parameters(J=0.18).build().A[1, 2] == pytest.approx(200 / 0.18)
    dc = load_spec(br.DC_SPEC).plant
    names = {p.name for p in dc.parameters()}
    assert {
        "friction.bearing",
        "viscous.bearing",
        "inertia_scale.bearing",
        "input_gain_scale",
        "time_scale",
    } <= names
    p2 = dc.with_parameters(**{"inertia_scale.bearing": 2.0}).build()
    assert p2.B[1, 0] == pytest.approx(125.0) and p2.A[1, 1] == pytest.approx(-6.3)
    assert p2.friction[0].column[1] == pytest.approx(5000.0)
    p3 = dc.with_parameters(time_scale=2.0, input_gain_scale=1.5).build()
    assert p3.A[0, 1] == pytest.approx(0.5) and p3.B[1, 0] == pytest.approx(250 * 1.5 / 2)


def test_every_effect_gives_bounded_candidates_that_change_the_model():
    for spec_path in (br.KIM_SPEC, br.DC_SPEC):
        m = model_from_spec(load_spec(spec_path))
        for replay in ("plant", "closed"):
            ctx = Context(m, 0.05, 0.5, np.ones(m.build().n_states), replay)
            cands = all_candidates(ctx)
            assert {c.effect for c in cands} <= set(MODULES)
            for c in cands:
                lo, hi = c.bounds
                assert lo <= c.nominal <= hi and lo < hi, c
                other = hi if c.nominal != hi else lo
                changed = apply_all(m, {c: other})
                assert (changed.plant, changed.loop) != (m.plant, m.loop), c.key
    kim = all_candidates(Context(model_from_spec(load_spec(br.KIM_SPEC)), 0.05, 0.5, np.ones(4), "closed"))
    # today's 11 and input gain and offset on the bundled joint (no TIME_SCALE parameter there; no
    # PWM bridge stated: its amplifier is linear)
    assert {c.effect for c in kim} == set(MODULES) - {"time_scale", "pwm_coast"}
    m = model_from_spec(load_spec(br.KIM_SPEC))
    pwm = m.changed(pwm_supply=12.0)  # the same joint behind a PWM bridge
    (coast,) = [c for c in all_candidates(Context(pwm, 0.05, 0.5, np.ones(4))) if c.effect == "pwm_coast"]
    assert coast.bounds == (0.0, 1.0) and coast.nominal == 0.0
    assert apply_all(pwm, {coast: 1.0}).options().pwm_coast == 1.0


@pytest.mark.slow
def test_open_loop_record_needs_no_controller():
    spec, _, rec, truth = case("dc/dead_zone")
    d = diagnose(spec, None, from_arrays(rec.t, rec.y, None, rec.u), effects=["dead_zone", "saturation"])
    assert d.names == ("dead_zone",) and d.controller is None
    assert d.missing_effects[0].value == pytest.approx(truth["dead_zone"], rel=0.01)


@pytest.mark.parametrize(
    "dt, T, words",
    [
        (5.0, 0.05, "milliseconds"),
        (50.0, 0.05, "milliseconds"),
        (0.5, 0.01, "coarser than the"),
        (2.0, 0.001, "coarser than the controller's sample time"),
        (0.03, 0.05, "neither one row per sample"),
    ],
)
def test_record_checks_before_anything_runs(dt, T, words):
    t = np.arange(200) * dt
    data = from_arrays(t, np.zeros(200), np.zeros(200), np.zeros(200))
    with pytest.raises(DataError, match=words):
        check_record(data, T)


def test_record_check_gap_and_length(monkeypatch):
    from servosynth.verification.discrepancy import data as data_mod

    t = np.concatenate([np.arange(100) * 0.005, 2.0 + np.arange(100) * 0.005])
    with pytest.raises(DataError, match="gap"):
        check_record(from_arrays(t, np.zeros(200), np.zeros(200)), 0.05)
    monkeypatch.setattr(data_mod, "MAX_SAMPLES", 100)
    t = np.arange(300) * 0.05
    with pytest.raises(DataError, match="handles up to 100"):
        check_record(from_arrays(t, np.zeros(300), np.zeros(300)), 0.05)


@pytest.mark.slow
def test_closed_loop_statistics_from_r_only():
    """Without the logged command: the loop replayed from r with the spec's measurement chain, compared by
    step-envelope and hunting statistics. Kim's amplifier dead band is found within 10 %."""
    spec, ctl, rec, _ = case("kim/dead_band")
    m = model_from_spec(spec).changed(**{k: br.KIM_BENCH[k] for k in ("sensor_noise", "adc_step")})
    # a few candidates (the dead band's look-alikes among them) keep it short; selection is tested above
    d = diagnose(
        m,
        ctl,
        from_arrays(rec.t, rec.y, rec.r, None),
        max_effects=2,
        replay_mode="closed",
        effects=["dead_zone", "coulomb_friction", "saturation", "sensor_lag"],
    )
    assert d.replay == "closed"
    assert d.names == ("dead_zone",), d.verdict
    assert d.missing_effects[0].value == pytest.approx(0.06, rel=0.1)
    assert d.missing_effects[0].found_by == "closed-loop statistics"


@pytest.mark.slow
def test_r_only_rebuilds_the_command_through_the_controller():
    """Without u the DC motor's command is rebuilt from y and r through the controller: the 0.8 V dead
    band comes out right and alone (the closed-loop statistics gave 0.40 V and a friction change);
    the replay floor is the rebuilt command's (the controller's own noise through its integrator)."""
    spec, ctl, rec, _ = case("dc/dead_zone")
    d = diagnose(spec, ctl, from_arrays(rec.t, rec.y, rec.r, None))
    assert d.replay == "controller" and d.names == ("dead_zone",), d.verdict
    assert d.missing_effects[0].value == pytest.approx(0.8, rel=0.01)
    assert d.missing_effects[0].found_by == "plant replay of the command rebuilt by the controller"
    floor = d.measurement["replay_floor"]
    assert d.noise_floor < floor and d.rms_after <= 1.15 * floor
    assert any("integrators' state at the record start" in w for w in d.warnings)
    assert any("invisible from r alone" in w for w in d.warnings)  # the floor is far above the noise
    # under integral control a load torque is the integrators' unknown start state: no candidate
    assert not any(c.effect == "constant_disturbance" for c in d.candidates)


def test_noise_response_of_the_controller_is_linear():
    from servosynth.verification.discrepancy.command import noise_response, rebuilt_command

    spec, ctl, *_ = case("dc/none")
    rng = np.random.default_rng(1)
    y, r = rng.standard_normal(50), rng.standard_normal(50)
    n = 1e-3 * rng.standard_normal(50)
    np.testing.assert_allclose(
        rebuilt_command(ctl, y + n, r) - rebuilt_command(ctl, y, r), noise_response(ctl, n), atol=1e-12
    )


def test_replay_of_the_nominal_plant_is_exact_on_a_noise_free_record():
    spec, _, _, _ = case("kim/none")
    sd = __import__("yaml").safe_load(br.KIM_SPEC.read_text())
    ctl = br.Controller.from_spec(sd, json.loads(br.KIM_GAINS.read_text())["gains"])
    rec = br.run(
        br.kim_plant(), ctl, br.Bench(delay=0.01), br.steps((0.525, 0.2), t_final=4), 4.0, record_dt=0.005
    )
    m = model_from_spec(spec).changed(computational_delay=0.01)
    K = 80
    log = command_log(rec.t, rec.u, 0.05, K)
    keep = rec.t <= K * 0.05
    rp = plant_replay(m, log.held, 0.05, rec.t[keep], 0.0)
    assert np.abs(rp.y - rec.y[keep]).max() < 2e-5  # cubic interpolation of a T/4 output grid


def test_model_is_a_plain_pair():
    m = Model(load_spec(br.DC_SPEC).plant, {"dead_zone": 0.1})
    assert m.changed(dead_zone=0.2).loop["dead_zone"] == 0.2 and m.loop["dead_zone"] == 0.1
