"""Lockstep simulation of many plants (simulate_batch) against one-at-a-time simulate(): states, commands,
and the friction events (stick, breakaway, reversal of both elements, several in one sample, a joint that
ends stuck) event by event; the runs the batch hands to the scalar event code."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from servosynth.plants import kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.verification.references import Ramp, Step
from servosynth.verification.sampled import Exact, LoopOptions, expm_small, simulate, simulate_batch
from servosynth.verification.sampled import batch as lockstep
from servosynth.verification.sampled.expm import expm_batch

T = 0.05
# eq (11), read from the example where the paper's numbers live
_EXAMPLE = yaml.safe_load((Path(__file__).parents[2] / "examples" / "kim_flexible_joint.yaml").read_text())
L1 = [_EXAMPLE["paper"]["gains"][f"K{i}"] for i in range(1, 7)]


def _plants(n, seed=0):
    rng = np.random.default_rng(seed)
    base = kim_flexible_joint()
    fm, fl = base.friction[0].level, base.friction[1].level
    J, a, b = rng.uniform(0.1, 0.3, n), rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 1.5, n)
    return [kim_flexible_joint(J=J[i], Fm=fm * a[i], F=fl * b[i]) for i in range(n)]


def _ctrl():
    return DelayedOutputController(DelayedOutputStructure(T, h=2, n_delays=3, n_integrators=2), L1)


class _PlainPI:
    """A controller simulate_batch cannot vectorise (called run by run)."""

    T = T

    def initial_state(self, y0):
        return np.zeros(1)

    def step(self, state, y, r):
        e = r - y
        return 3.0 * e + 5.0 * state[0], state + T * e


class _PlainP:
    """Proportional control (run by run). With the amplifier's dead band the joint ends stuck short of the
    reference, after the load has reversed while sliding."""

    T = T

    def initial_state(self, y0):
        return np.zeros(0)

    def step(self, state, y, r):
        return 8.0 * (r - y), state


def _assert_same(batch, one):
    assert len(batch) == len(one)
    for b, s in zip(batch, one, strict=True):
        np.testing.assert_allclose(b.x, s.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.u, s.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.y_measured, s.y_measured, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b.stuck, s.stuck)
        assert [(e.element, e.kind) for e in b.events] == [(e.element, e.kind) for e in s.events]
        np.testing.assert_allclose([e.t for e in b.events], [e.t for e in s.events], rtol=0, atol=1e-12)
        assert b.stats.n_friction_events == s.stats.n_friction_events > 0
        assert b.stats.n_stick_intervals == s.stats.n_stick_intervals
        assert b.stats.n_matrix_exponentials >= 3 ** len(b.friction_names)  # every mode, up front
        assert b.stats.substeps_per_interval == s.stats.substeps_per_interval


@pytest.mark.parametrize(
    "loop",
    [
        LoopOptions(),
        LoopOptions(sensor_lag=0.01, disturbance=0.05),
        LoopOptions(saturation=3.0, dac_step=1e-3, adc_step=1e-4),
        LoopOptions(sensor_noise=5e-4, noise_seed=7, dead_zone=0.05, backlash=0.02),
    ],
)
def test_batch_equals_one_at_a_time(loop):
    plants, ctrl = _plants(6), _ctrl()
    _assert_same(
        simulate_batch(plants, ctrl, Step(0.2), 15.0, loop=loop),
        # run r of a batch draws its noise from seed noise_seed + r
        [
            simulate(p, ctrl, Step(0.2), 15.0, loop=loop.replace(noise_seed=loop.noise_seed + r))
            for r, p in enumerate(plants)
        ],
    )


@pytest.mark.parametrize(
    "loop",
    [
        LoopOptions(dead_zone=0.3),
        LoopOptions(dead_zone=0.3, sensor_lag=0.01, sensor_noise=2e-4, backlash=0.05),
    ],
)
def test_event_path_every_kind_of_event(loop):
    plants = _plants(6, seed=3)
    one = [
        simulate(p, _PlainP(), Step(0.2), 15.0, loop=loop.replace(noise_seed=loop.noise_seed + r))
        for r, p in enumerate(plants)
    ]
    _assert_same(simulate_batch(plants, _PlainP(), Step(0.2), 15.0, loop=loop), one)
    # what the case exercises (on the scalar reference)
    seen = {(e.element, e.kind) for s in one for e in s.events}
    assert {k for _, k in seen} == {"stick", "breakaway", "reversal"}
    assert {el for el, _ in seen} == {"motor", "load"}
    per_sample = [
        np.bincount(np.floor(np.array([e.t for e in s.events]) / T + 1e-9).astype(int)) for s in one
    ]
    assert max(c.max() for c in per_sample) >= 2
    assert any(s.stuck[-1].all() and s.events[-1].t < 5.0 for s in one)  # stuck for good


def test_event_lists_equal_the_scalar_code():
    """The Monte-Carlo's runs (eq (11) gains, 30 s step): every event the scalar code logs, in the same
    order, of the same element and kind, at the same time to 1e-12 s; the same stuck samples."""
    plants, ctrl = _plants(8, seed=4), _ctrl()
    batch = simulate_batch(plants, ctrl, Step(0.2), 30.0)
    for b, p in zip(batch, plants, strict=True):
        s = simulate(p, ctrl, Step(0.2), 30.0)
        assert len(b.events) == len(s.events) > 30
        assert [(e.element, e.kind) for e in b.events] == [(e.element, e.kind) for e in s.events]
        np.testing.assert_allclose([e.t for e in b.events], [e.t for e in s.events], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b.stuck, s.stuck)


@pytest.mark.parametrize("max_steps", [0, 1])
def test_runs_handed_to_the_scalar_code(monkeypatch, max_steps):
    """A run the batch leaves undecided in a sample (its event search takes too many steps) takes that
    sample through the scalar event code; its events logged so far in the sample are dropped."""
    calls = []
    scalar = lockstep._Lockstep._scalar
    monkeypatch.setattr(lockstep._Lockstep, "_scalar", lambda self, *a: calls.append(1) or scalar(self, *a))
    monkeypatch.setattr(lockstep, "_MAX_STEPS", max_steps)
    plants, ctrl = _plants(4, seed=5), _ctrl()
    _assert_same(
        simulate_batch(plants, ctrl, Step(0.2), 10.0), [simulate(p, ctrl, Step(0.2), 10.0) for p in plants]
    )
    assert len(calls) > 10


def test_batch_of_plants_with_different_substep_grids_and_a_moving_start():
    # a stiffer joint needs 10 event-detection substeps per sample instead of 6
    plants = [
        kim_flexible_joint(J=0.3),
        kim_flexible_joint(J=0.12, Ks=900.0),
        kim_flexible_joint(J=0.2, Ks=60.0),
    ]
    ctrl, x0 = _ctrl(), [0.0, 0.3, 0.0, -0.2]
    batch = simulate_batch(plants, ctrl, Step(0.2), 15.0, x0=x0)
    _assert_same(batch, [simulate(p, ctrl, Step(0.2), 15.0, x0=x0) for p in plants])
    assert [b.stats.substeps_per_interval for b in batch] == [6, 10, 6]
    batch = simulate_batch(plants, ctrl, Step(0.2), 8.0, max_substep=0.004)
    _assert_same(batch, [simulate(p, ctrl, Step(0.2), 8.0, solver=Exact(0.004)) for p in plants])


def test_batch_without_friction():
    plants, ctrl, loop = _plants(3), _ctrl(), LoopOptions(friction=False)
    for b, p in zip(simulate_batch(plants, ctrl, Step(0.2), 5.0, loop=loop), plants, strict=True):
        s = simulate(p, ctrl, Step(0.2), 5.0, loop=loop)
        np.testing.assert_allclose(b.x, s.x, rtol=0, atol=1e-12)
        assert b.events == s.events == ()


def test_expm_batch_is_expm_small_matrix_by_matrix():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(30, 9, 9)) * rng.choice([0.01, 1.0, 30.0], size=30)[:, None, None]
    E = expm_batch(A)
    for a, e in zip(A, E, strict=True):
        np.testing.assert_array_equal(e, expm_small(a))


def test_batch_generic_controller_and_ramp():
    plants, ctrl = _plants(3, seed=1), _PlainPI()
    _assert_same(
        simulate_batch(plants, ctrl, Ramp(0.05), 10.0),
        [simulate(p, ctrl, Ramp(0.05), 10.0) for p in plants],
    )


def test_batch_rejects_mixed_structures():
    plants = _plants(2)
    with pytest.raises(ValueError, match="one structure"):
        simulate_batch([plants[0], plants[1].without_friction()], _ctrl(), Step(0.2), 1.0)


def test_repeat_runs_on_one_plant_reuse_its_modes_exactly():
    plant, ctrl = _plants(1, seed=2)[0], _ctrl()
    other = DelayedOutputController(ctrl.structure, [2.5, 1.0, 0.0, 0.2, 7.0, 6.0])
    first = simulate(plant, ctrl, Step(0.2), 10.0)
    simulate(plant, other, Step(0.2), 10.0, loop=LoopOptions(computational_delay=0.01))
    again = simulate(plant, ctrl, Step(0.2), 10.0)
    fresh = simulate(_plants(1, seed=2)[0], ctrl, Step(0.2), 10.0)
    np.testing.assert_array_equal(again.x, first.x)
    np.testing.assert_array_equal(again.x, fresh.x)
    assert first.stats.n_matrix_exponentials > 0 and again.stats.n_matrix_exponentials == 0
    # a plant changed in place is not served from the cache
    plant.friction[1].column[1] *= 2.0
    changed = simulate(plant, ctrl, Step(0.2), 10.0)
    assert changed.stats.n_matrix_exponentials > 0
    assert np.max(np.abs(changed.x - first.x)) > 1e-6
