"""Checks on known signals: second-order step metrics against the analytic response, limit-cycle
detection on synthetic tails, stability, steady-state error, effort and saturation time."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from servosynth.verification.checks import (
    detect_limit_cycle,
    detect_limit_cycles,
    is_stable,
    peak_effort,
    saturation_time,
    steady_state_error,
    step_metrics,
)

ZETA, WN = 0.3, 2.0


def second_order(t):
    wd = WN * np.sqrt(1 - ZETA**2)
    return 1 - np.exp(-ZETA * WN * t) * (np.cos(wd * t) + ZETA / np.sqrt(1 - ZETA**2) * np.sin(wd * t))


def test_step_metrics_second_order_against_analytic():
    t = np.arange(0, 20, 1e-4)
    m = step_metrics(t, 3.0 * second_order(t), 3.0)
    wd = WN * np.sqrt(1 - ZETA**2)
    assert m.overshoot == pytest.approx(np.exp(-ZETA * np.pi / np.sqrt(1 - ZETA**2)), rel=1e-6)
    assert m.peak_time == pytest.approx(np.pi / wd, abs=1e-4)
    # last exit from the 2 % band: the latest root of |e| = 0.02 before the envelope drops below it
    e = lambda s: abs(1 - second_order(s)) - 0.02  # noqa: E731
    t_env = -np.log(0.02 * np.sqrt(1 - ZETA**2)) / (ZETA * WN)
    grid = np.linspace(0.1, t_env, 20001)
    v = np.array([e(s) for s in grid])
    i = np.flatnonzero(v > 0)[-1]
    ts = brentq(e, grid[i], grid[i + 1])
    assert m.settling_time == pytest.approx(ts, abs=1e-6)
    t10 = brentq(lambda s: second_order(s) - 0.1, 0, 1.0)
    t90 = brentq(lambda s: second_order(s) - 0.9, 0, np.pi / wd)
    assert m.rise_time == pytest.approx(t90 - t10, abs=1e-7)
    assert m.settled


def test_step_metrics_unsettled_record():
    t = np.linspace(0, 3, 301)
    m = step_metrics(t, 1 - np.exp(-0.5 * t), 1.0)
    assert m.overshoot == 0.0 and np.isinf(m.settling_time) and not m.settled


def test_limit_cycle_on_synthetic_sinusoid_tail():
    t = np.arange(0, 60, 0.05)
    y = 0.2 + 0.03 * np.sin(1.1 * t + 0.3) + 0.1 * np.exp(-t)
    lc = detect_limit_cycle(t, y)
    assert lc.present
    # sampled at 0.05 s the half peak-to-peak misses the crest by at most A (1 - cos(w dt / 2))
    assert lc.amplitude == pytest.approx(0.03, rel=2e-3)
    assert lc.omega == pytest.approx(1.1, rel=5e-3)
    assert lc.fundamental_amplitude == pytest.approx(0.03, rel=5e-3)


def test_limit_cycle_riding_on_a_ramp_is_detrended():
    t = np.arange(0, 60, 0.05)
    lc = detect_limit_cycle(t, 0.05 * t + 0.01 * np.sin(2.0 * t))
    # the trend is removed exactly (fitted with the sinusoid), leaving the crest sampling error
    assert lc.present and lc.amplitude == pytest.approx(0.01, rel=2e-3)
    assert lc.fundamental_amplitude == pytest.approx(0.01, rel=1e-6)
    assert lc.omega == pytest.approx(2.0, rel=5e-3)


def test_resting_tail_has_no_limit_cycle():
    t = np.arange(0, 30, 0.05)
    lc = detect_limit_cycle(t, 0.2 * (1 - np.exp(-t)))
    assert not lc.present
    assert lc.amplitude < lc.threshold


def test_decaying_oscillation_is_not_a_limit_cycle():
    t = np.arange(0, 60, 0.05)
    lc = detect_limit_cycle(t, 0.2 + 0.1 * np.exp(-0.2 * t) * np.sin(3 * t))
    assert not lc.present and lc.decay_ratio < 0.5
    # one that is still well above the threshold in the tail: only the decay test rejects it; the
    # two halves of the 18 s tail hold peaks e^{-0.9} apart (sampled peaks and the half-period
    # phase: 0.39 instead of 0.41)
    lc = detect_limit_cycle(t, 0.2 + 0.1 * np.exp(-0.1 * t) * np.sin(3 * t))
    assert lc.amplitude > 5 * lc.threshold and lc.n_crossings > 10
    assert lc.decay_ratio == pytest.approx(np.exp(-0.9), rel=0.05) and not lc.present


def test_limit_cycles_of_many_rows_equal_one_at_a_time():
    t = np.arange(0, 60, 0.05)
    tri = np.abs(((t / 0.05).round() % 8) - 4.0)  # integer samples: some sit exactly on the mid-level
    rows = [
        0.2 + 0.03 * np.sin(1.1 * t + 0.3) + 0.1 * np.exp(-t),
        0.05 * t + 0.01 * np.sin(2.0 * t),
        0.2 + 0.1 * np.exp(-0.1 * t) * np.sin(3 * t),
        0.2 + 0.1 * np.exp(-0.2 * t) * np.sin(3 * t),
        tri,
    ]
    for one, many in zip([detect_limit_cycle(t, y) for y in rows], detect_limit_cycles(t, rows), strict=True):
        assert (one.present, one.n_crossings) == (many.present, many.n_crossings)
        assert (many.threshold, many.omega_fft) == (one.threshold, one.omega_fft)
        # the trend-and-frequency refinement stops at a 1e-9 relative change of omega
        for f in ("omega", "amplitude", "fundamental_amplitude", "decay_ratio"):
            assert getattr(many, f) == pytest.approx(getattr(one, f), rel=1e-9, abs=0), f
        np.testing.assert_array_equal(many.y, one.y)
    # tails that are round-off only (their decay ratio and frequency mean nothing)
    flat = [0.2 * (1 - np.exp(-t)), np.full_like(t, 0.2)]
    for one, many in zip([detect_limit_cycle(t, y) for y in flat], detect_limit_cycles(t, flat), strict=True):
        assert not one.present and not many.present
        assert many.amplitude == pytest.approx(one.amplitude, abs=1e-15)


def _sol(t, y, r, u=None, T=0.05):
    u = np.zeros_like(t) if u is None else u
    return SimpleNamespace(t=t, y=y, r=r, x=y[:, None], u=u, u_command=u, T=T, sample_times=t)


def test_is_stable_definition():
    t = np.arange(0, 40, 0.05)
    r = np.ones_like(t)
    assert is_stable(_sol(t, 1 - np.exp(-t) * np.cos(3 * t), r)).stable
    assert is_stable(_sol(t, 1 + 0.02 * np.sin(1.1 * t), r)).stable  # bounded limit cycle
    grow = is_stable(_sol(t, 1 + 1e-3 * np.exp(0.1 * t) * np.sin(2 * t), r))
    assert not grow.stable and grow.reason == "error grows" and grow.growth_ratio > 1
    assert not is_stable(_sol(t, np.full_like(t, np.nan), r)).stable


def test_steady_state_error_effort_and_saturation():
    t = np.arange(0, 10, 0.05)
    r = 0.05 * t
    sol = _sol(t, r - 0.01, r, u=np.where(t < 1.0, 2.0, 0.5))
    e = steady_state_error(sol, tail=0.2)
    assert e.max_abs == pytest.approx(0.01) and e.mean == pytest.approx(0.01)
    assert peak_effort(sol).value == 2.0 and peak_effort(sol).time == 0.0
    st = saturation_time(sol, 2.0)
    assert st.n_samples == 20 and st.seconds == pytest.approx(1.0)
