"""diagnose on a user's own linear plant, records written as a user's CSV (a reviewer's cases).

The plant is ``belt_axis.yaml`` beside this file (a belt-driven linear axis, rail friction 3 N) under
the gains of ``belt_axis_gains.json``. Records come from benchrigs/joint.py, logged at ~0.5 ms against a 2 ms
controller, written by ``benchrig.write_csv`` (7 significant digits, so a row taken just before a
sample instant is stamped with the instant itself) and read back by the CSV loader.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchrigs import joint as br
from servosynth import methods
from servosynth.spec import load_spec
from servosynth.verification.discrepancy import diagnose
from servosynth.verification.discrepancy.command import (
    command_log,
    controller_replay,
    lattice_step,
    sampled,
    stamp_error,
)
from servosynth.verification.discrepancy.data import load_csv
from servosynth.verification.discrepancy.effects import Candidate
from servosynth.verification.discrepancy.fit import fit_candidate, polish

HERE = Path(__file__).resolve().parent
SPEC = HERE / "belt_axis.yaml"
GAINS = HERE / "belt_axis_gains.json"
T = 0.002


def _record(tmp_path, name, *, delay=0.0, noise=2e-6, rail=None, t_final=3.0):
    """The belt axis on the bench: steps of 5 cm and back to 2 cm, optionally a true computational
    delay, sensor noise ``noise`` (with a 1 um ADC and a 0.5 um recorder quantum when noisy) and the
    rail friction raised to ``rail`` N; returned as read back from its CSV."""
    spec = yaml.safe_load(SPEC.read_text())
    gains = json.loads(GAINS.read_text())["gains"]
    sec = {**spec["plant"], "friction": [dict(f) for f in spec["plant"]["friction"]]}
    if rail is not None:
        sec["friction"][0]["level"] = rail
    bench = br.Bench(sensor_noise=noise, adc_step=1e-6 if noise else None, seed=3, delay=delay)
    rec = br.run(
        br.linear_plant(sec),
        br.Controller.from_spec(spec, gains),
        bench,
        br.steps((0.1, 0.05), (1.5, 0.02), t_final=t_final),
        t_final,
        record_dt=0.0005,
        rec_noise=noise / 2,
        rec_quantum=5e-7 if noise else 0.0,
        u_quantum=20 / 65536,
    )
    path = tmp_path / f"{name}.csv"
    br.write_csv(rec, path)
    return load_csv(path)


def _diagnose(data, **kw):
    spec = load_spec(SPEC)
    ctl = methods.get(spec.method.kind).controller(spec, json.loads(GAINS.read_text())["gains"])
    return diagnose(spec, ctl, data, **kw)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.0005, 0.0013])
def test_change_phase_of_a_csv_command_log(tmp_path, delay):
    """Stamps rounded to 7 digits: a command switched at the sample instants is phase 0 (the interval
    starts at 0), not a phase a rounding error short of T; true delays are still found."""
    data = _record(tmp_path, "log", delay=delay, t_final=1.5)
    e = stamp_error(data.t)
    assert e == pytest.approx(5e-7)  # 7 digits at 1 to 10 s
    log = command_log(data.t, data.u, T, int(1.5 / T) - 1, e)
    lo, hi = log.delay_interval
    # rows ~0.5 ms apart (+- 0.125 ms jitter): a change pinned to about half a row spacing
    assert log.coverage == 1.0 and lo <= delay <= hi and hi - lo < 0.3e-3, (lo, hi)
    if delay == 0.0:
        assert lo == 0.0 and hi < 4 * e
    assert stamp_error(np.arange(100) * 1e-3 + np.pi) < 1e-15  # stamps at full precision


@pytest.mark.parametrize("delay", [0.0, 0.0004])
def test_change_instants_are_known_to_the_stamps_rounding(delay):
    """T = 1/512 s is not on a 7-digit grid: a row taken just before a change can be stamped after
    it. Unwidened, those rows leave no phase that 90 % of the changes allow (the delay went
    unmeasured); widened by the stamps' rounding, every change allows the true one."""
    Ts, K = 1 / 512, 1500
    rng = np.random.default_rng(0)
    levels = np.round(rng.normal(size=K + 2), 4)
    t = np.arange(0, K * Ts, Ts / 4)
    t[1:] += rng.uniform(-Ts / 16, Ts / 16, t.size - 1)
    near = np.arange(1, K) * Ts + delay + rng.uniform(-4e-7, 4e-7, K - 1)  # rows within 0.4 us of a change
    t = np.sort(np.concatenate([t, near]))
    u = levels[np.floor((t - delay) / Ts).astype(int) + 1]
    stamps = np.array([float(f"{v:.7g}") for v in t])
    log = command_log(stamps, u, Ts, K - 2, stamp_error(stamps))
    lo, hi = log.delay_interval
    assert log.coverage == 1.0 and lo <= delay <= hi and hi - lo < 3e-7, (lo, hi)


@pytest.mark.slow
@pytest.mark.parametrize("delay, named", [(0.0, ()), (0.0005, ("delay",))])
def test_zero_delay_record_names_no_delay(tmp_path, delay, named):
    """A record of the spec's own loop names nothing (it named a one-sample delay, 0.002 s = T); the
    same loop with a true 0.5 ms delay names that delay."""
    d = _diagnose(_record(tmp_path, "rec", delay=delay))
    assert d.names == (named or ("none",)), d.verdict
    for f in d.missing_effects:
        assert f.value == pytest.approx(delay, abs=2e-6)
    assert d.command.delay_interval[0] <= delay <= d.command.delay_interval[1]
    # the gains that ran: no 'check the gains file' (the noise-diluted gain had read -0.05 and 0.195)
    assert d.controller.consistent and not any("gains file" in w for w in d.warnings), d.warnings


@pytest.mark.parametrize("true", [4.5, 4.4321, 1.234])
def test_polished_fit_reaches_the_bottom_of_a_sharp_valley(true):
    """On a noise-free record a friction level's RSS is a narrow valley: 4.49992 N for the true 4.5 N
    left 58 x the RSS at the bottom (curvature ~1e10 relative to it). The 1-D search stops a step of
    its scale short of it (2 x the RSS here); polished on the residual, the fit reaches the bottom."""
    c = Candidate("coulomb_friction", "friction.rail", "N", (0.0, 7.58), 3.0, scale="log0")

    def residual(v):
        return np.array([1.0, 1e5 * (v - true)])

    fit = fit_candidate(c, lambda v: float(residual(v) @ residual(v)), 2, 2.0)
    assert fit.rss > 1.01  # where the search stopped (what decided the look-alikes)
    fine = polish(fit, residual, 2.0)
    assert fine.rss < 1.0 + 1e-6 and fine.value == pytest.approx(true, abs=1e-7)
    assert fine.n_evaluations > fit.n_evaluations and "polished" in fine.status


@pytest.mark.slow
def test_raised_rail_friction_is_not_named_a_dead_band_without_the_ambiguity(tmp_path):
    """Rail friction 4.5 N instead of 3 N on a noise-free record. Its fit had stopped short of 4.5 N
    (4.49992 N, RMS 4 x the dead band's) and a 0.45 V dead band was named as if the record preferred
    it. Both reach the same RMS at their bottoms: the record cannot tell them apart, so the pair is
    reported and the name comes from the documented ranking rule."""
    d = _diagnose(_record(tmp_path, "fr", noise=0.0, rail=4.5))
    pair = {"coulomb_friction[rail side]", "dead_zone[amplifier]"}
    if d.names != ("coulomb_friction",):
        assert d.names == ("dead_zone",), d.verdict
        (a,) = d.ambiguous
        assert set(a.effects) == pair and a.rule.startswith("named by the ranking rule"), d.verdict
        assert "dead_zone > coulomb_friction" in a.rule
    fr = next(f for f in d.candidates if f.effect == "coulomb_friction")
    dz = next(f for f in d.candidates if f.effect == "dead_zone")
    assert fr.value == pytest.approx(4.5, rel=1e-4)
    assert fr.rss <= 1.01 * dz.rss  # the true effect fits at least as well as its look-alike


def test_command_quantum_of_a_log_written_to_7_digits():
    """u on a 16-bit grid over +-10 V written with %.7g: values near 2 V are off the grid by up to
    5e-7 V and the smallest gap is 3.050e-4, not 20/65536. The step is still found (it sets the
    replay floor), and a grid finer than the values' own rounding is not claimed."""
    rng = np.random.default_rng(1)
    q = 20 / 65536
    u = np.array([float(f"{v:.7g}") for v in np.round(rng.uniform(-2.5, 2.5, 4000) / q) * q])
    assert lattice_step(u) == pytest.approx(q, rel=1e-7)
    assert lattice_step(np.array([float(f"{v:.7g}") for v in rng.normal(0, 0.05, 4000)])) == 0.0


@pytest.mark.slow
def test_noise_free_record_is_at_the_floor_of_its_command_quantum(tmp_path):
    """No noise, u logged to 16 bits: the replay is off by the logged command's quantum alone, and
    the verdict says the residual is at that floor (it said 102 x the floor of y alone, unexplained)."""
    d = _diagnose(_record(tmp_path, "clean", noise=0.0))
    assert d.names == ("none",) and d.explained, d.verdict
    assert d.command.resolution == pytest.approx(20 / 65536, rel=1e-7)
    assert d.rms_after <= 1.15 * d.measurement["replay_floor"]


@pytest.mark.slow
@pytest.mark.parametrize("scale, consistent", [(1.0, True), (0.8, False)])
def test_controller_replay_tells_the_gains_that_ran_through_the_noise(tmp_path, scale, consistent):
    """K1..K3 ~ 1e4 V/m on a 1 um encoder: the replayed command's sample-to-sample differences are
    mostly its response to the record's noise. Over a stride where that response is small the gains
    that ran are consistent (gain within 10 % of 1) and gains 0.8 x those are not."""
    data = _record(tmp_path, "cr")
    K = int(np.floor(data.t[-1] / T + 1e-9))
    log = command_log(data.t, data.u, T, K, stamp_error(data.t))
    spec = load_spec(SPEC)
    gains = {k: scale * v for k, v in json.loads(GAINS.read_text())["gains"].items()}
    ctl = methods.get(spec.method.kind).controller(spec, gains)
    r_s = data.r[np.clip(np.searchsorted(data.t, np.arange(K + 1) * T, side="right") - 1, 0, None)]
    y_err = sampled(data.t, 1e-6 * np.random.default_rng(0).standard_normal(data.t.size), T, K)
    cr = controller_replay(ctl, sampled(data.t, data.y[:, 0], T, K), r_s, log.held, y_err)
    assert cr.stride > 1 and cr.consistent is consistent, cr
    assert cr.gain == pytest.approx(1 / scale, rel=0.1)
    # without the noise model the gain is diluted towards 0 (what warned 'check the gains file')
    assert controller_replay(ctl, sampled(data.t, data.y[:, 0], T, K), r_s, log.held).gain < 0.5
