"""The signal chain as data: LoopOptions and the spec's verification section follow the stage declarations,
each stage's one behaviour gives the same values on plain floats and on arrays, and the scalar run, the
lockstep batch and a replay of a record apply the same stages."""

import math

import numpy as np
import pytest

from servosynth.plants import kim_flexible_joint
from servosynth.spec_base import VerificationSpec, verification_section
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.verification.references import Step
from servosynth.verification.sampled import LoopOptions, chain, simulate, simulate_batch

T = 0.05
GAINS = [1.8, 0.9, -0.3, 0.25, 9.0, 6.5]


def _ctrl():
    return DelayedOutputController(DelayedOutputStructure(T, h=2, n_delays=3, n_integrators=2), GAINS)


def test_loop_options_are_the_chain_fields_in_signal_order():
    params = chain.params()
    assert list(LoopOptions().as_dict()) == [p.name for p in params]
    assert all(getattr(LoopOptions(), p.name) == p.default for p in params)
    names = [p.name for p in params]
    # the bench's order: sensor, sampler, controller, DAC, log point, amplifier, hold, bridge, plant
    assert names.index("sensor_lag") < names.index("sensor_noise") < names.index("adc_step")
    assert names.index("adc_step") < names.index("dac_step") < names.index("command_offset")
    assert names.index("command_offset") < names.index("backlash") < names.index("dead_zone")
    assert names.index("dead_zone") < names.index("saturation") < names.index("computational_delay")


@pytest.mark.parametrize("p", [p for p in chain.params() if p.lower is not None], ids=lambda p: p.name)
def test_options_and_section_hold_each_declared_bound(p):
    below = p.lower if p.strict else p.lower - 1
    with pytest.raises(ValueError, match=p.name):
        LoopOptions(**{p.name: below})
    if p.in_spec:
        info = VerificationSpec.model_fields[p.name]
        bounds = {type(m).__name__: m for m in info.metadata}
        assert ("Gt" if p.strict else "Ge") in bounds
        default = p.default if p.section_default is ... else p.section_default
        assert info.default == default and info.description == p.description


def test_section_lists_every_spec_field_of_the_chain_and_its_alias():
    chain_fields = {p.name for p in chain.params() if p.in_spec}
    scenario = {"step", "ramp_slope", "t_final", "tail_fraction"}
    assert set(VerificationSpec.model_fields) == chain_fields | scenario
    assert "command_offset" not in VerificationSpec.model_fields  # a diagnosis fits it, a spec cannot
    assert VerificationSpec.model_validate({"quantization": 0.01}).dac_step == 0.01
    with pytest.raises(ValueError, match="pwm_supply: needed when pwm_coast > 0"):
        VerificationSpec.model_validate({"pwm_coast": 0.5})
    v = VerificationSpec.model_validate({"dead_zone": 0.2, "saturation": 4.0, "step": 0.3})
    assert v.loop_options() == LoopOptions(dead_zone=0.2, saturation=4.0)


ALGEBRAIC = [s for s in chain.stages(chain.ALGEBRAIC)]
_VALUES = {"sensor_noise": (0.01, 3), "adc_step": (0.003,), "dac_step": (0.01,), "command_offset": (0.07,)}
_VALUES |= {"backlash": (0.3,), "dead_zone": (0.25,), "saturation": (1.1,)}


@pytest.mark.parametrize("stage", ALGEBRAIC, ids=lambda s: s.name)
def test_one_behaviour_gives_the_same_values_on_floats_and_on_arrays(stage):
    """Records through a stage: each sample by sample on plain floats (one run), and all together as
    arrays (the batch's runs; run r of the batch draws the noise of seed + r): equal values."""
    names = [p.name for p in stage.params]
    loop = LoopOptions(**dict(zip(names, _VALUES[names[0]], strict=True)))
    assert stage.acts(loop)
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-2, 2, 40), [0.0, -0.25, 0.25, 1.1, -1.1]])
    runs = np.stack([np.roll(x, r) for r in range(5)], axis=1)
    n = x.size
    many = chain.Pipe(loop, (stage.at,), chain.ARRAY, chain.Start(n, 5, 0.0, T))
    together = np.array([many(runs[k], k) for k in range(n)])
    for r in range(5):
        run = loop.replace(noise_seed=loop.noise_seed + r)
        one = chain.Pipe(run, (stage.at,), chain.SCALAR, chain.Start(n, None, 0.0, T))
        alone = [one(v, k) for k, v in enumerate(runs[:, r].tolist())]
        assert all(isinstance(v, float) for v in alone)
        np.testing.assert_array_equal(together[:, r], alone)


def test_a_record_through_the_amplifier_equals_the_scalar_chain_at_rest_on_its_first_command():
    loop = LoopOptions(command_offset=0.1, backlash=0.4, dead_zone=0.3, saturation=1.5, dac_step=0.01)
    u = 2.0 * np.sin(np.arange(300) * 0.07) + 0.5
    whole = chain.apply_sequence(loop, ("amplifier",), u)
    # the play rests on the first input it sees: the first command plus the offset
    pipe = chain.Pipe(loop, ("amplifier",), chain.SCALAR, chain.Start(u.size, None, float(u[0]) + 0.1, T))
    np.testing.assert_array_equal(whole, [pipe(v, k) for k, v in enumerate(u.tolist())])
    # the DAC sits before the log point: a record of logged commands does not pass it again
    assert not np.array_equal(whole, chain.apply_sequence(loop, ("command", "amplifier"), u))


def _doubler_stage():
    gain = chain.Param("test_gain", float, 1.0, "-", "amplifier gain error, -", lower=0, strict=True)
    return chain.Stage(
        "test gain", "amplifier", (gain,), step=lambda ops, x, g, k: (x * g, g), active=lambda v: v[0] != 1.0
    )


@pytest.fixture
def doubler():
    chain.register(_doubler_stage())
    yield
    chain.unregister("test gain")


def test_a_registered_stage_is_a_field_everywhere_and_acts_in_every_path(doubler):
    assert "test_gain" in LoopOptions().as_dict() and "test_gain" in LoopOptions.__doc__
    assert [s.name for s in chain.stages(("amplifier",))][-1] == "test gain"  # after the saturation
    section = verification_section()
    assert issubclass(section, VerificationSpec) and "test_gain" in section.model_fields
    assert section.model_validate({"test_gain": 2.0}).loop_options().test_gain == 2.0
    plant, ctrl = kim_flexible_joint(), _ctrl()
    plain = simulate(plant, ctrl, Step(0.2), 4.0, loop=LoopOptions(saturation=2.0))
    at_one = simulate(plant, ctrl, Step(0.2), 4.0, loop=LoopOptions(saturation=2.0, test_gain=1.0))
    np.testing.assert_array_equal(plain.x, at_one.x)
    loop = LoopOptions(saturation=2.0, test_gain=2.0)
    doubled = simulate(plant, ctrl, Step(0.2), 4.0, loop=loop)
    # after the saturation: the applied command is twice the limited one
    np.testing.assert_allclose(doubled.u, 2.0 * np.clip(doubled.u_command, -2.0, 2.0), rtol=0, atol=0)
    (batch,) = simulate_batch([plant], ctrl, Step(0.2), 4.0, loop=loop)
    np.testing.assert_allclose(batch.x, doubled.x, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(chain.apply_sequence(loop, ("amplifier",), [0.5, 3.0]), [1.0, 4.0])


def test_registration_refuses_a_taken_name_and_keeps_the_bundled_chain():
    with pytest.raises(ValueError, match="already in the chain"):
        chain.register(chain.Stage("another play", "amplifier", (chain.params()[0],), step=lambda *a: a[1:3]))
    with pytest.raises(ValueError, match="bundled"):
        chain.unregister("play")
    with pytest.raises(ValueError, match="has a step"):
        chain.Stage("x", "plant", (), step=lambda *a: a)
    assert verification_section() is VerificationSpec


def test_scalar_rounding_leaves_non_finite_values_as_numpy_does():
    for v in (math.inf, -math.inf):
        assert chain.SCALAR.round(v) == np.round(v)
    assert math.isnan(chain.SCALAR.round(math.nan))
    assert chain.SCALAR.round(2.5) == np.round(2.5) == 2.0
