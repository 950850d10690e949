"""The event kernel one run and the lockstep batch share: the earliest root of the event polynomials
against numpy's roots (crossings and dips between two scan points), the consistent mode after an event,
and a property test that the scalar path and the batch path give the same events and states."""

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from servosynth.plants import kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.verification.references import Step
from servosynth.verification.sampled import LoopOptions, simulate, simulate_batch
from servosynth.verification.sampled.events import earliest_roots, pick, violations
from tests.support import ROOT

T = 0.05
_EXAMPLE = yaml.safe_load((ROOT / "examples" / "kim_flexible_joint.yaml").read_text())
L1 = np.array([_EXAMPLE["paper"]["gains"][f"K{i}"] for i in range(1, 7)])


def _ascending(roots, scale=1.0, K=12):
    """Coefficients (ascending, length K) of ``scale * prod (s - r)`` times a factor positive on [0, 1]."""
    c = np.poly(roots)[::-1] * scale * (-1) ** len(roots)  # positive at 0 for roots > 0
    c = np.convolve(c, [1.0, 0.3])  # (1 + 0.3 s): no root in [0, 1]
    return np.concatenate([c, np.zeros(K - c.size)])


def _earliest(c):
    r = np.roots(c[::-1][np.argmax(np.abs(c[::-1]) > 0) :])
    real = r[(np.abs(r.imag) < 1e-9) & (r.real > 0) & (r.real <= 1)].real
    return real.min() if real.size else None


def test_earliest_roots_agree_with_numpy_roots_for_crossings_and_dips():
    """Runs of four polynomials each: simple crossings, two roots closer than the scan's spacing (a dip
    between two positive scan values), roots beyond 1 and none; each run's earliest root and row."""
    rng = np.random.default_rng(3)
    runs, want = [], []
    for _ in range(60):
        polys = []
        for _ in range(4):
            kind = rng.integers(4)
            if kind == 0:
                polys.append(_ascending([rng.uniform(0.02, 1.0)], rng.uniform(0.5, 2)))
            elif kind == 1:  # a dip: both roots inside one scan substep (1/16)
                a = rng.uniform(0.05, 0.9)
                polys.append(_ascending([a, a + rng.uniform(1e-4, 0.02)], rng.uniform(0.5, 2)))
            elif kind == 2:
                polys.append(_ascending([rng.uniform(1.2, 3.0)]))
            else:
                polys.append(_ascending([1.5, 2.5]))
        C = np.array(polys).T
        runs.append(C)
        roots = [_earliest(C[:, j]) for j in range(4)]
        hits = [(r, j) for j, r in enumerate(roots) if r is not None]
        want.append(min(hits) if hits else None)
    C = np.array(runs)
    hit = earliest_roots(C)
    got = {int(r): (s, int(j)) for r, s, j in zip(*hit, strict=True)}
    for r, w in enumerate(want):
        if w is None:
            assert r not in got
        else:
            assert got[r][1] == w[1] and got[r][0] == pytest.approx(w[0], rel=1e-10, abs=1e-12)
        # a run's answer does not depend on the runs beside it (the scalar path is a stack of one)
        alone = earliest_roots(C[r : r + 1])
        assert (alone is None) == (r not in got)
        if alone is not None:
            assert alone[1][0] == pytest.approx(got[r][0], rel=1e-15) and alone[2][0] == got[r][1]
    assert sum(w is None for w in want) > 0 and len(got) > 30


def test_violations_and_pick_choose_the_consistent_mode_fewest_sliding_first():
    levels, scale = np.array([0.1, 0.2]), np.array([1.0, 1.0])
    # candidates: both stuck; first sliding +; first sliding -
    lam = np.array([[0.15, 0.05], [0.0, 0.05], [0.0, 0.05]])  # element 0 needs 0.15 > its level to hold
    sacc = np.array([[0.0, 0.0], [2.0, 0.0], [-2.0, 0.0]])  # it accelerates the + way
    free = np.array([True, True])
    v = violations(lam, sacc, free, levels, scale)
    np.testing.assert_allclose(v, [0.5, 0.0, 2.0])
    assert pick(v) == 1
    assert pick(v + 1.0) == 1  # none consistent: the least violating
    assert pick(v, np.array([True, False, True])) == 0
    # a velocity already moving is no wrong-way start
    assert violations(lam[2:], sacc[2:], np.array([False, True]), levels, scale)[0] == 0.0


def _controller(scale):
    return DelayedOutputController(DelayedOutputStructure(T, h=2, n_delays=3, n_integrators=2), L1 * scale)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    J=st.lists(st.floats(0.1, 0.3), min_size=2, max_size=4),
    friction=st.tuples(st.floats(0.3, 2.0), st.floats(0.3, 2.0)),
    gains=st.lists(st.floats(0.85, 1.15), min_size=6, max_size=6),
    dead_zone=st.sampled_from([0.0, 0.05]),
)
@pytest.mark.slow
def test_scalar_and_batch_paths_give_the_same_events_and_states(J, friction, gains, dead_zone):
    """Random joints (load inertia, both friction levels), gains around eq (11) and an amplifier dead
    band: every event of the scalar path in the batch's, of the same element and kind, at the same time
    to 1e-12 relative, the same stuck samples, and states to 1e-12 of their peak.

    The tolerance is the numerics': both locate an event on the same exact solution to ``1e-16`` of a
    substep, by the same kernel; they order the floating-point operations differently (Taylor terms by
    recursion or stacked, a root polished in plain floats or in numpy), a few ulp per event, which the
    loop carries on over the run."""
    base = kim_flexible_joint()
    plants = [
        kim_flexible_joint(
            J=j, Fm=base.friction[0].level * friction[0], F=base.friction[1].level * friction[1]
        )
        for j in J
    ]
    ctrl, loop = _controller(np.array(gains)), LoopOptions(dead_zone=dead_zone)
    batch = simulate_batch(plants, ctrl, Step(0.2), 10.0, loop=loop)
    for b, p in zip(batch, plants, strict=True):
        s = simulate(p, ctrl, Step(0.2), 10.0, loop=loop)
        assert [(e.element, e.kind) for e in b.events] == [(e.element, e.kind) for e in s.events]
        tb, ts = np.array([e.t for e in b.events]), np.array([e.t for e in s.events])
        assert np.all(np.abs(tb - ts) <= 1e-12 * np.maximum(ts, T))
        np.testing.assert_array_equal(b.stuck, s.stuck)
        np.testing.assert_allclose(b.x, s.x, rtol=0, atol=1e-12 * max(np.abs(s.x).max(), 1e-300))
