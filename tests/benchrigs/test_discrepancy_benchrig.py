"""The independent bench rig (benchrigs/joint.py) against the replay simulator: on loops without noise
both must give the same samples, so that records from the rig test the diagnosis and not a
difference between two simulators."""

import json

import numpy as np
import pytest
import yaml

from benchrigs import joint as br
from servosynth import methods
from servosynth.spec import load_spec as load_spec_path
from servosynth.spec import parse_spec
from servosynth.verification.references import Tabulated
from servosynth.verification.sampled import LoopOptions, simulate


def _both(spec_path, gains_path, bench: br.Bench, loop: dict, plant_params: dict, edges, tf):
    spec_d = yaml.safe_load(spec_path.read_text())
    gains = json.loads(gains_path.read_text())["gains"]
    rig_plant = (
        br.kim_plant(**plant_params) if "parameters" in spec_d["plant"] else br.linear_plant(spec_d["plant"])
    )
    rec = br.run(rig_plant, br.Controller.from_spec(spec_d, gains), bench, br.steps(*edges, t_final=tf), tf)
    if plant_params:
        spec_d["plant"]["parameters"] = plant_params
    spec = parse_spec(spec_d, "spec")
    ctl = methods.get(spec.method.kind).controller(spec, gains)
    ts, vs = [0.0], [0.0]
    for a, b in edges:
        ts, vs = ts + [a, a + 1e-4], vs + [vs[-1], b]
    # both start in the rig's equilibrium: the spring and the integrator hold the load torque
    x0, _, xi0 = br.equilibrium(rig_plant, br.Controller.from_spec(spec_d, gains), 0.0, bench.load_torque)
    start = _HeldStart(ctl, xi0)
    sol = simulate(
        spec.plant.build(), start, Tabulated(ts + [tf], vs + [vs[-1]]), tf, loop=LoopOptions(**loop), x0=x0
    )
    return rec, sol


class _HeldStart:
    """The spec's controller with its integrators preset (the rig's equilibrium)."""

    def __init__(self, ctl, xi0):
        self.ctl, self.xi0, self.T = ctl, xi0, ctl.T

    def initial_state(self, y0):
        return self.ctl.initial_state(y0, self.xi0)

    def step(self, state, y, r):
        return self.ctl.step(state, y, r)


@pytest.mark.slow
@pytest.mark.parametrize(
    "bench, loop, params",
    [
        (br.Bench(), {}, {}),
        (
            br.Bench(delay=0.015, load_torque=0.2, sensor_lag=0.03),
            dict(computational_delay=0.015, disturbance=0.2, sensor_lag=0.03),
            {},
        ),
        (
            br.Bench(dead_band=(0.06, 0.06), saturation=0.4, play=0.02, dac_step=0.005),
            dict(dead_zone=0.06, saturation=0.4, backlash=0.02, dac_step=0.005),
            {"J": 0.18},
        ),
        (br.Bench(), {}, {"backlash": 5e-4}),
        (
            br.Bench(delay=0.015, load_torque=0.2),
            dict(computational_delay=0.015, disturbance=0.2),
            {"backlash": 5e-4},
        ),
        (br.Bench(), {}, {"backlash": 5e-3, "F": 0.0, "Fm": 0.0}),
    ],
    ids=[
        "nominal",
        "delay+torque+lag",
        "amplifier+inertia",
        "gear_backlash",
        "gear_backlash+delay+torque",
        "gear_backlash_no_friction",
    ],
)
def test_rig_matches_replay_simulator_on_kim(bench, loop, params):
    """The contact switches of gear backlash (hybrid modes, exact) against the rig's DOP853 at rtol
    1e-12 with the dead band in its right-hand side: the same samples to 1e-9."""
    rec, sol = _both(br.KIM_SPEC, br.KIM_GAINS, bench, loop, params, [(0.525, 0.2), (4.025, 0.05)], 8.0)
    if params.get("backlash"):
        assert sol.stats.n_contact_events >= 5  # the teeth part and meet again
    if params.get("F", 1.0):
        assert sol.stats.n_friction_events > 10  # stick-slip is exercised
    np.testing.assert_allclose(rec.y_true, sol.y_measured, atol=1e-9)
    np.testing.assert_allclose(rec.u_command, sol.u_command, atol=1e-8)


def test_rig_matches_replay_simulator_on_dc_motor():
    bench = br.Bench(dead_band=(0.8, 0.8), delay=0.002)
    loop = dict(dead_zone=0.8, computational_delay=0.002)
    rec, sol = _both(br.DC_SPEC, br.DC_GAINS, bench, loop, {}, [(0.1025, 0.5), (1.5025, 0.2)], 3.0)
    np.testing.assert_allclose(rec.y_true, sol.y_measured, atol=1e-9)
    np.testing.assert_allclose(rec.u_command, sol.u_command, atol=1e-8)


def test_record_has_the_bench_nuisances():
    _, _, rec, _ = br.make_case("kim/none", t_final=4.0)
    dt = np.diff(rec.t)
    assert 0.0025 < dt.min() < 0.004 and 0.006 < dt.max() < 0.0075  # jittered stamps around 5 ms
    q = br.KIM_RECORD["rec_quantum"]
    np.testing.assert_allclose(rec.y / q, np.round(rec.y / q), atol=1e-6)  # recorder quantum
    resid = rec.y - np.interp(rec.t, rec.sample_t, rec.y_true)
    assert 4e-4 < np.std(resid) < 8e-4  # recorder noise


@pytest.mark.slow
def test_gear_backlash_in_every_strategy_and_the_batch():
    """Stiff (Radau with events) and simulate_batch against the exact strategy on a 2 mrad play; a play
    of width 0 is the linear spring."""
    from servosynth.verification.references import Step
    from servosynth.verification.sampled import Stiff, simulate_batch

    spec = load_spec_path(br.KIM_SPEC)
    ctl = methods.get(spec.method.kind).controller(spec, json.loads(br.KIM_GAINS.read_text())["gains"])
    plant = spec.plant.with_parameters(backlash=2e-3).build()
    exact = simulate(plant, ctl, Step(0.2), 6.0)
    assert exact.stats.n_contact_events >= 5
    stiff = simulate(plant, ctl, Step(0.2), 6.0, solver=Stiff(rtol=1e-10, atol=1e-12))
    assert stiff.stats.n_contact_events == exact.stats.n_contact_events
    np.testing.assert_allclose(stiff.y, exact.y, atol=1e-9)
    (batch,) = simulate_batch([plant], ctl, Step(0.2), 6.0)
    np.testing.assert_allclose(batch.y, exact.y, atol=1e-12)
    fine = simulate(plant, ctl, Step(0.2), 6.0, output_dt=0.0125)
    np.testing.assert_allclose(fine.y[::4], exact.y, atol=1e-12)
    none = simulate(spec.plant.build(), ctl, Step(0.2), 6.0)
    zero = simulate(spec.plant.with_parameters(backlash=0.0).build(), ctl, Step(0.2), 6.0)
    assert zero.stats.n_contact_events == 0
    np.testing.assert_array_equal(zero.y, none.y)
    assert np.abs(exact.y - none.y).max() > 1e-3  # the play is visible
