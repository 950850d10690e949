"""diagnose on a real bench record it did not make: the micromouse wheel-speed staircase.

The record (examples/bench_records/micromouse, CERN-OHL-P-2.0) is a Pololu 30:1 gearmotor on a
DRV8833 bridge, PWM stepped by one count a second from -254 to 255 at the firmware's default PWM
frequency. Its speed is 0 for commands up to about ±40 counts (the dead band) and then rises
four times faster than the datasheet's gain before flattening: with the bridge coasting between
pulses the current stops and the terminals sit at the back-EMF, so the mean voltage is not duty
times battery. The spec states the bridge's supply, which makes coast-mode PWM a candidate: then
the coast, the friction that is the dead band and a 13 % higher gain are named and the misfit falls
by 91 %. Without the supply no candidate describes the curve, and the honest answer is
"unexplained", never a named look-alike.
"""

from __future__ import annotations

import json
import runpy

import numpy as np
import pytest

from tests.support import ROOT, run_cli

BENCH = ROOT / "examples" / "bench_records" / "micromouse"
convert = runpy.run_path(str(BENCH / "to_record.py"))


def test_the_converter_writes_si_units_with_the_speed_one_sample_after_its_command(tmp_path):
    t, u, y = convert["record"]()
    raw = np.genfromtxt(BENCH / "wheelSpeedCalibration3.csv", delimiter=",", names=True)
    assert t.size == raw.size == 510
    assert np.allclose(np.diff(t), 1.1)  # s, from the 1100 ms rows
    assert u[0] == pytest.approx(-254 / 255 * 7.931)  # V
    assert y[5] == pytest.approx(raw["rightSpeedRpm"][4] * np.pi / 30)  # rad/s, one row later
    convert["write"](tmp_path / "r.csv")
    assert (tmp_path / "r.csv").read_text().splitlines()[0] == "t,u,y"


@pytest.mark.slow
def test_diagnose_names_coast_mode_pwm_and_the_friction_dead_band_and_the_misfit_falls_by_91_percent(
    tmp_path,
):
    from servosynth.diagnose import load_data
    from servosynth.io import load_spec_file
    from servosynth.verification.discrepancy import diagnose

    rec = tmp_path / "record.csv"
    convert["write"](rec)
    spec = BENCH / "gearmotor_speed.yaml"
    before = spec.read_bytes()
    out, upd = tmp_path / "d.json", tmp_path / "u.yaml"
    p = run_cli("diagnose", spec, "--data", rec, "--out", out, "--updated-spec", upd)
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    named = {m["name"]: m for m in d["missing_effects"]}
    assert list(named) == ["pwm_coast", "coulomb_friction", "input_gain_scale"]  # in the order found
    assert d["rms_after"] < 0.10 * d["rms_before"]  # rad/s: 13.2 -> 1.18, the item asks > 85 %
    coast, friction, gain = (named[k] for k in named)
    assert coast["parameters"]["pwm_coast"] > 0.95  # the current stops in (almost) every off-time
    # the friction is the dead band: the record's speed is exactly 0 from -1.21 to +1.37 V
    assert friction["unit"] == "V" and 1.2 < friction["parameters"]["friction.gearbox"] < 1.6
    lo, hi = friction["interval"]
    assert lo < friction["parameters"]["friction.gearbox"] < hi and hi - lo < 0.3
    assert 1.05 < gain["parameters"]["scale"] < 1.2
    # still 11x the floor away: said, with what the search reached
    assert d["explained"] is False and "unexplained" in d["verdict"]
    assert d["ambiguous"] == []  # under coast a dead band gives a step in speed, not the S-curve
    assert spec.read_bytes() == before
    # the README states these numbers
    from tests.examples.test_notes import Note

    Note("README.md").section("A real record.").check(
        "Then `diagnose` names `pwm_coast` {} [{}, {}], `coulomb_friction` {} V-equivalent [{}, {}] {*} and "
        "`input_gain_scale` {} [{}, {}], and the residual falls from {} to {} rad/s (−{} %)",
        coast["parameters"]["pwm_coast"],
        *coast["interval"],
        friction["parameters"]["friction.gearbox"],
        *friction["interval"],
        gain["parameters"]["scale"],
        *gain["interval"],
        d["rms_before"],
        d["rms_after"],
        100 * (1 - d["rms_after"] / d["rms_before"]),
    )
    # the updated spec reproduces the record to what the diagnosis reached
    again = diagnose(load_spec_file(upd, warn=False), None, load_data(rec), effects=())
    assert again.rms_before == pytest.approx(d["rms_after"], rel=0.02)


@pytest.mark.slow
def test_without_the_bridge_supply_diagnose_says_the_real_record_is_unexplained(tmp_path):
    rec = tmp_path / "record.csv"
    convert["write"](rec)
    text = (BENCH / "gearmotor_speed.yaml").read_text()
    spec = tmp_path / "no_supply.yaml"
    spec.write_text(text[: text.index("verification:")])  # a linear amplifier: no coast candidate
    out = tmp_path / "d.json"
    p = run_cli("diagnose", spec, "--data", rec, "--out", out, "--updated-spec", tmp_path / "u.yaml")
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    assert d["missing_effects"] == [] and d["explained"] is False
    assert d["rms_before"] > 100 * d["noise_floor"]  # rad/s: the nominal model is far off
    assert "unexplained" in d["verdict"] and "not a proof of no effect" in d["verdict"]
    best = d["candidates"][0]
    assert best["name"] == "input_gain_scale" and 1.1 < best["parameters"]["scale"] < 1.3  # steep middle
    assert best["rms"] > 0.7 * d["rms_before"]  # and it explains little
    assert "pwm_coast" not in {c["name"] for c in d["candidates"]}
    # the look-ahead tried pairs and refused its best (a saturation and a gain mimic the curve), logged
    (pair,) = [s for s in d["steps"] if s.get("look_ahead")]
    assert pair["accepted"] is False and 0.5 < pair["excess_explained"] < 0.9
    (friction,) = [c for c in d["candidates"] if c["name"] == "coulomb_friction"]
    assert friction["unit"] == "V"  # the spec's units.force, not N·m


def test_an_encoder_at_constant_speed_is_not_a_noiseless_record():
    """One count per sample exactly: the second difference is 0 to rounding, but the comparison of a
    continuous replay with counts is never closer than the count's q / sqrt(12)."""
    from servosynth.verification.discrepancy.residual import noise_floor

    q = 2 * np.pi / 4096  # rad per count
    t = np.arange(2000) * 0.002
    y = q * np.arange(2000) + q * np.floor(np.arange(2000) / 700)  # constant speed, two extra counts
    assert noise_floor(t, y) == pytest.approx(q / np.sqrt(12), rel=1e-9)
    rng = np.random.default_rng(1)
    noisy = np.round((q * np.arange(2000) + rng.normal(0, 3 * q, 2000)) / q) * q
    assert noise_floor(t, noisy) == pytest.approx(3 * q, rel=0.1)  # noise above the quantum wins
