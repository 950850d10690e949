"""diagnose on PWM staircases it did not make: an H-bridge that really switches (benchrigs/pwm.py,
exact armature and stick-slip physics, an encoder counting over a window), against the datasheet
model a user writes (gain 1/Ke, time constant tau_m, no friction) with the bridge's supply stated.

* Brake (slow-decay) mode: the current is continuous and the mean voltage is duty x supply, so the
  only missing effect is the friction (the dead band's steady-state twin) and the bridge's coast is
  not named.
* Coast (fast-decay) mode with a fast armature (L/R a twentieth of the PWM period): the friction
  dead band and the coast explain the staircase only together (neither alone fits its S-curve), so
  the pair is found by looking one effect ahead.
* Coast mode with the default armature (L/R an eighth of the period): the current's rise eats part
  of every on-time, a duty-dependent loss no candidate describes; the pair is named and the rest
  is said to be unexplained.
"""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from benchrigs import pwm as rig
from tests.examples.test_notes import Note
from tests.support import run_cli

COUNTS = tuple(range(-255, 256, 5))
HOLD = 1.0  # s: coast mode settles in about tau_m / D, slow near the dead band


def spec_text(m: rig.Motor) -> str:
    k_tau = m.gain / m.tau_m
    return f"""name: gearmotor on an H-bridge (bench rig)
plant:
  model: linear
  A: [[{-1 / m.tau_m:.6g}]]
  B: [{k_tau:.6g}]
  C: [1.0]
  friction:
    - {{name: gearbox, level: 0.0, velocity_index: 0, column: [{k_tau:.6g}]}}
  units: {{input: V, output: rad/s, force: V}}
sample_time: {HOLD}
method: {{kind: delayed_output_lq, h: 1, n_delays: 0, integrators: 1, Q: [1, 1], R: 1.0,
          initial_condition: relaxed}}
verification:
  pwm_supply: {m.Vs}
"""


README = Note("README.md").section("A real record.")


def fall(d: dict) -> float:
    """How much of the residual RMS the named effects removed, %."""
    return 100 * (1 - d["rms_after"] / d["rms_before"])


def diagnose_rig(tmp_path, motor: rig.Motor) -> dict:
    rec = rig.record(COUNTS, motor=motor, hold=HOLD, speed_noise=0.05, seed=1)
    rec.write_csv(tmp_path / "rec.csv")
    (tmp_path / "spec.yaml").write_text(spec_text(motor))
    out = tmp_path / "d.json"
    p = run_cli(
        "diagnose",
        tmp_path / "spec.yaml",
        "--data",
        tmp_path / "rec.csv",
        "--out",
        out,
        "--updated-spec",
        tmp_path / "u.yaml",
    )
    assert p.returncode == 0, p.stderr
    return json.loads(out.read_text())


@pytest.mark.slow
def test_brake_mode_staircase_names_the_friction_dead_band_alone(tmp_path):
    m = replace(rig.DEFAULT_MOTOR, decay="slow")
    d = diagnose_rig(tmp_path, m)
    assert [e["name"] for e in d["missing_effects"]] == ["coulomb_friction"]
    (f,) = d["missing_effects"]
    assert f["parameters"]["friction.gearbox"] == pytest.approx(m.friction_v, rel=0.02)  # V-equivalent
    assert d["rms_after"] < 0.15 * d["rms_before"] and d["explained"]
    README.check(
        "in brake mode `diagnose` names the friction alone ({} V [{}, {}] for a true 1.3 V, −{} %)",
        f["parameters"]["friction.gearbox"],
        *f["interval"],
        fall(d),
    )


@pytest.mark.slow
def test_coast_mode_staircase_names_the_friction_and_the_coast_together(tmp_path):
    m = replace(rig.DEFAULT_MOTOR, L=0.5e-3)  # L/R = 31 us, the PWM period 1 ms
    d = diagnose_rig(tmp_path, m)
    names = [e["name"] for e in d["missing_effects"]]
    assert names == ["coulomb_friction", "pwm_coast"]  # found together, the ranking rule's order
    friction, coast = d["missing_effects"]
    # above the true 1.3 V: the current's rise still costs a little of each on-time
    assert 1.3 <= friction["parameters"]["friction.gearbox"] < 1.5
    assert coast["parameters"]["pwm_coast"] > 0.9
    assert d["rms_after"] < 0.15 * d["rms_before"]  # the item's > 85 %
    README.check(
        "it names `coulomb_friction` {} V and `pwm_coast` {} together by the look-ahead (−{} %, {}× the "
        "replay floor left)",
        friction["parameters"]["friction.gearbox"],
        coast["parameters"]["pwm_coast"],
        fall(d),
        d["rms_after"] / d["measurement"]["replay_floor"],
    )
    pair = [s for s in d["steps"] if s.get("look_ahead")]
    assert len(pair) == 1 and pair[0]["accepted"] and pair[0]["excess_explained"] >= 0.9
    assert any(
        s["effect"].startswith(("coulomb_friction", "saturation")) and s["accepted"] is False
        for s in d["steps"]
    )  # the single step alone was refused
    first = d["steps"][0]  # the greedy step before the look-ahead
    assert not first.get("look_ahead") and first["accepted"] is False and first["excess_explained"] < 0.5


@pytest.mark.slow
def test_coast_mode_with_a_slow_armature_is_named_and_the_rest_said_unexplained(tmp_path):
    d = diagnose_rig(tmp_path, rig.DEFAULT_MOTOR)  # L/R = 125 us, an eighth of the period
    assert {e["name"] for e in d["missing_effects"]} >= {"coulomb_friction", "pwm_coast"}
    assert d["rms_after"] < 0.5 * d["rms_before"]
    assert d["explained"] is False and "unexplained" in d["verdict"]
    README.check(
        "with the default {} µs armature the pair is named (−{} %)", 1e6 * rig.DEFAULT_MOTOR.tau_e, fall(d)
    )
