"""Adding a plant or a method is one class and one registration line, a loop-side effect its chain stage
and its discrepancy candidate, a parameter effect its candidate: toys of each run every command.

The toy plant is a first-order speed loop (a motor with a time constant and Coulomb friction), the toy
method a sampled proportional-integral law whose gains place the closed-loop pole. Neither is known to
the command line, the report or the sweep; they work because those only ask the objects. The toy's own
command (``toy-settle``) and ``synth`` flag (``--pole``) appear on the command line because it declares
them. The toy loop effect is an amplifier slew-rate limit (a stage after the log point, and the
candidate that fits it), the toy parameter effect a time constant other than the spec's (a look-alike of
the bundled time_scale, ranked before it); diagnose names each on a record made by an independent closed
form of the toy loop.
"""

from __future__ import annotations

import json
import math
import types
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import pytest
import yaml
from pydantic import Field

from servosynth import cli, methods, plant_specs, spec
from servosynth.blocks import Section, table
from servosynth.design import Design, Structure
from servosynth.methods.base import Command, Method, SynthOption
from servosynth.plant_specs.base import PlantSpec
from servosynth.plants import FrictionElement, LinearPlant
from servosynth.plants.parameters import Parameter, Role
from servosynth.results import Outcome, Requirement, VerificationResult
from servosynth.spec_base import StrictModel
from servosynth.verification.discrepancy import effects
from servosynth.verification.discrepancy.effects import Candidate
from servosynth.verification.discrepancy.effects.inertia_scale import scale_candidates
from servosynth.verification.sampled import chain


class ToyPlantSpec(PlantSpec):
    """``tau w' = -w + gain u - friction sign(w)`` (w in rad/s, u in V)."""

    model: Literal["toy_speed_loop"]
    tau: float = Field(0.2, gt=0, description="s")
    gain: float = Field(3.0, gt=0, description="rad/s per V")
    friction: float = Field(0.05, ge=0, description="N·m, with a unit torque column")

    output_units = "rad/s"
    input_units = "V"

    def build(self) -> LinearPlant:
        col = np.array([1.0 / self.tau])
        return LinearPlant(
            [[-1.0 / self.tau]],
            [self.gain / self.tau],
            [1.0],
            friction=(FrictionElement("shaft", self.friction, 0, col),),
            E_disturbance=col,
            name="toy",
        )

    def parameters(self):
        return (
            Parameter("tau", self.tau, "s", Role.TIME_SCALE),
            Parameter("gain", self.gain, "rad/s/V", Role.INPUT_GAIN),
            Parameter("friction", self.friction, "N·m", Role.COULOMB, "shaft", velocity_index=0),
        )

    def _with(self, values):
        return self.model_copy(update=values)


@dataclass(frozen=True)
class _PI:
    T: float
    Kp: float
    Ki: float

    def initial_state(self, y0):
        return 0.0

    def step(self, xi, y, r):
        e = r - y
        return self.Kp * e + self.Ki * xi, xi + self.T * e


class ToyStructure(Structure):
    """The toy law's structure: its sample time T (s)."""

    sources: ClassVar[dict[str, tuple[str, str]]] = {"T": ("sample_time", "s")}
    T: float

    @property
    def gain_names(self):
        return ("Kp", "Ki")


class ToyDesign(Design):
    method: Literal["toy_pi"] = "toy_pi"
    structure: ToyStructure


class ToyGainSpec(StrictModel):
    kind: Literal["toy_pi"]
    pole: float = Field(0.9, gt=0, lt=1, description="closed-loop pole of the sampled loop")


class ToyPI(Method):
    kind = "toy_pi"
    title = "a toy PI law by pole placement"
    Spec = ToyGainSpec
    Design = ToyDesign
    plants = ("toy_speed_loop",)
    requirements = frozenset({"overshoot"})
    commands = (Command("toy-settle", "the final value of the toy's step", "settle"),)
    synth_options = (SynthOption("pole", "P", "place the closed-loop pole at P", "pole to place"),)

    def structure(self, spec):
        return ToyStructure(T=spec.sample_time)

    def controller(self, spec, design):
        law = self.gains_of(spec, design)
        return _PI(law.structure.T, law.gains["Kp"], law.gains["Ki"])

    def synth(self, spec):
        s, p = self.structure(spec), spec.plant
        a = math.exp(-s.T / p.tau)
        b = p.gain * (1 - a)
        Kp = (a - spec.method.pole) / b  # deadbeat-free first-order placement, integral slow
        return ToyDesign(
            structure=s,
            gains={"Kp": Kp, "Ki": 0.2 * Kp / p.tau},
            status="placed",
            outcome=Outcome.OK,
            success=True,
            spectral_radius=abs(a - b * Kp),
            spectral_radius_meaning="pole of the proportional loop",
            control_law="u = Kp e + Ki ∫e",
        )

    def summary(self, design):
        return f"toy PI: Kp {design.gains['Kp']:.4g}, Ki {design.gains['Ki']:.4g}"

    def _run(self, spec, design):
        from servosynth.verification.references import Step
        from servosynth.verification.sampled import simulate

        return simulate(
            spec.plant.build(),
            self.controller(spec, design),
            Step(1.0),
            3.0,
            loop=spec.verification.loop_options(),
        )

    def verify(self, spec, design):
        sol = self._run(spec, design)
        over = max(float(sol.y.max()) - 1.0, 0.0)
        req = {"stable": Requirement(None, None, bool(np.all(np.isfinite(sol.y))))}
        if spec.requirements.overshoot is not None:
            req["overshoot"] = Requirement.upper(over, spec.requirements.overshoot)
        gains = self.gains_of(spec, design).gains
        return VerificationResult(self.kind, dict(gains), req, extra={"final": float(sol.y[-1])})

    def verify_summary(self, result):
        return f"toy verify: final {result.extra['final']:.4g}"

    def evaluate_point(self, spec, design, options):
        sol = self._run(spec, design)
        return {
            "stable": True,
            "limit_cycle_amplitude": 0.0,
            "steady_state_error": abs(1 - float(sol.y[-1])),
            "overshoot": max(float(sol.y.max()) - 1.0, 0.0),
            "peak_effort": float(np.abs(sol.u).max()),
        }

    def settle(self, spec, design):
        return {"final": float(self._run(spec, design).y[-1])}

    def settle_summary(self, result):
        return f"toy settles at {result['final']:.4g}"

    def report_sections(self, spec, design, ctx):
        return [Section("Toy design", (table(("gain", "value"), list(design.gains.items())),))]


@pytest.fixture
def toys():
    plant_specs.register_plant(ToyPlantSpec)
    methods.register(ToyPI)
    yield
    del plant_specs._REGISTRY["toy_speed_loop"], methods._REGISTRY["toy_pi"]
    spec.registry_changed()


def _spec(tmp_path, **over):
    data = {
        "plant": {"model": "toy_speed_loop"},
        "method": {"kind": "toy_pi"},
        "sample_time": 0.01,
        "requirements": {"overshoot": 0.5},
        **over,
    }
    p = tmp_path / "toy.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_a_toy_plant_and_method_run_every_command(toys, tmp_path, capsys):
    s = _spec(tmp_path)
    assert cli.main(["check", str(s)]) == 0
    g = tmp_path / "g.json"
    assert cli.main(["synth", str(s), "--out", str(g)]) == 0
    design = json.loads(g.read_text())
    assert design["method"] == "toy_pi" and set(design["gains"]) == {"Kp", "Ki"}
    assert cli.main(["verify", str(s), "--gains", str(g)]) == 0
    assert "toy verify" in capsys.readouterr().out
    rep = tmp_path / "r.html"
    # registered in this process only, so the default sweep runs here (--workers 1)
    assert cli.main(["report", str(s), "--gains", str(g), "--out", str(rep), "--workers", "1"]) == 0
    html = rep.read_text()
    assert (
        "Toy design" in html and "friction_scale" in html
    )  # the default grid from the toy plant's Coulomb level
    sw = tmp_path / "s.parquet"
    assert (
        cli.main(
            [
                "sweep",
                str(s),
                "--gains",
                str(g),
                "--vary",
                "friction_scale=0:2:3",
                "--out",
                str(sw),
                "--workers",
                "1",
            ]
        )
        == 0
    )
    # a method without the command: one clear line, exit 2
    assert cli.main(["tune-limit-cycle", str(s), "--gains", str(g), "--out", str(tmp_path / "t.json")]) == 2
    assert "has no tune-limit-cycle step" in capsys.readouterr().err
    # the toy's own command and flag, built from its declarations
    assert cli.main(["toy-settle", str(s), "--gains", str(g), "--out", str(tmp_path / "t.json")]) == 0
    assert "toy settles at" in capsys.readouterr().out
    assert json.loads((tmp_path / "t.json").read_text())["final"] > 0
    assert cli.main(["synth", str(s), "--pole", "0.8", "--out", str(g)]) == 0
    assert cli.main(["synth", str(s), "--pole", "1.5"]) == 2
    assert "--pole: must be between 0 and 1, got 1.5" in capsys.readouterr().err
    kim = Path(__file__).parents[2] / "examples" / "kim_flexible_joint.yaml"
    assert cli.main(["synth", str(kim), "--pole", "0.8"]) == 2
    assert "--pole: method 'delayed_output_lq' has no pole to place" in capsys.readouterr().err


def test_the_spec_knows_the_registered_names(toys, tmp_path, capsys):
    assert cli.main(["check", str(_spec(tmp_path, method={"kind": "toy_pi", "pole": 1.5}))]) == 2
    assert "method.pole" in capsys.readouterr().err
    bad = _spec(tmp_path, requirements={"settling_time": 1.0})
    assert cli.main(["check", str(bad)]) == 2
    assert "requirements.settling_time: method 'toy_pi' does not evaluate it" in capsys.readouterr().err


def test_a_method_missing_a_part_fails_at_definition_naming_it():
    with pytest.raises(TypeError, match=r"lacks evaluate_point\(\)"):

        class Half(ToyPI):  # noqa: F841
            kind = "toy_half"
            evaluate_point = Method.evaluate_point


def test_a_plant_without_build_fails_at_registration():
    class NoBuild(PlantSpec):
        model: Literal["no_build"]

    with pytest.raises(TypeError, match=r"lacks build\(\)"):
        plant_specs.register_plant(NoBuild)


def test_the_command_modules_name_no_method():
    """The command line asks the registered methods; it names none of them and branches on none."""
    root = Path(__file__).parents[2] / "servosynth"
    for name in ("cli.py", "io.py", "report.py", "sweep.py", "diagnose.py"):
        text = (root / name).read_text()
        for kind in methods.methods():
            assert kind not in text, f"{name} names the method {kind!r}"


# ---- a loop-side effect: its chain stage and its discrepancy candidate, nothing else


def _slew(ops, x, state, k):
    step, out = state  # the largest change in one sample, the limiter's output
    out = ops.minimum(ops.maximum(x, out - step), out + step)
    return out, (step, out)


SLEW = chain.Stage(
    "slew-rate limit",
    "amplifier",
    (
        chain.Param(
            "slew_rate",
            float | None,
            None,
            "input units/s",
            "amplifier slew-rate limit |du/dt|, input units/s",
            lower=0,
            strict=True,
        ),
    ),
    step=_slew,
    start=lambda v, s: (v[0] * s.T, s.rest),
    stateful=True,
)


def _slew_candidates(ctx):
    hi = 2.0 * ctx.u_peak / ctx.T  # a limit above it never acts
    nominal = ctx.model.loop.get("slew_rate")
    return [
        Candidate(
            "slew_rate",
            "slew_rate",
            "input units/s",
            (hi / 2000.0, hi),
            hi if nominal is None else float(nominal),
            "amplifier",
            loop_key="slew_rate",
            none_at=hi if nominal is None else None,
            scale="log",
            convex=False,
        )
    ]


SLEW_EFFECT = types.SimpleNamespace(NAME="slew_rate", candidates=_slew_candidates)

# ---- a parameter effect: its candidate


def _time_constant_candidates(ctx):
    # a scale of each TIME_SCALE parameter, as the bundled time_scale, but ranked a more common cause
    return scale_candidates(ctx, "time_constant", Role.TIME_SCALE, "time constant", 3)


TIME_CONSTANT = types.SimpleNamespace(NAME="time_constant", candidates=_time_constant_candidates)


@pytest.fixture
def effects_at_run_time(toys):
    chain.register(SLEW)
    effects.register(SLEW_EFFECT)
    effects.register(TIME_CONSTANT)
    spec.registry_changed()
    yield
    chain.unregister(SLEW.name)
    effects.unregister(SLEW_EFFECT.NAME)
    effects.unregister(TIME_CONSTANT.NAME)
    spec.registry_changed()


def _closed_form_record(path, *, tau=0.2, gain=3.0, slew=None, T=0.01, seconds=6.0, sigma=2e-4):
    """The toy loop in closed form, written as a bench records it (t, y, r and the logged command u):
    the exact ZOH of ``tau w' = -w + gain u`` (no friction), the PI law of the synthesised gains on
    the noisy sample, and the applied command limited to ``slew`` per second after the log point."""
    Kp, Ki = _toy_gains(T, 0.2, 3.0)
    a = math.exp(-T / tau)
    K = int(round(seconds / T))
    rng = np.random.default_rng(5)
    w, xi, applied = 0.0, 0.0, 0.0
    rows = []
    for k in range(K):
        t = k * T
        r = 0.0 if t < 0.5 else (1.0 if int((t - 0.5) / 1.0) % 2 == 0 else -0.6)
        y = w + sigma * rng.standard_normal()
        e = r - y
        u = Kp * e + Ki * xi
        xi += T * e
        applied = u if slew is None else min(max(u, applied - slew * T), applied + slew * T)
        rows.append((t, y, r, u))
        w = a * w + (1 - a) * gain * applied
    path.write_text("t,y,r,u\n" + "".join(f"{t!r},{y!r},{r!r},{u!r}\n" for t, y, r, u in rows))
    return path


def _toy_gains(T, tau, gain, pole=0.9):
    a = math.exp(-T / tau)
    Kp = (a - pole) / (gain * (1 - a))
    return Kp, 0.2 * Kp / tau


def test_a_loop_effect_and_a_parameter_effect_registered_at_run_time_run_every_command(
    effects_at_run_time, tmp_path, capsys
):
    plain = _spec(tmp_path, plant={"model": "toy_speed_loop", "friction": 0.0})
    slewed = tmp_path / "slewed.yaml"
    slewed.write_text(
        yaml.safe_dump({**yaml.safe_load(plain.read_text()), "verification": {"slew_rate": 2.0}})
    )
    # check: the stage's field is a field of the spec's section, with its declared bound
    assert cli.main(["check", str(slewed)]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**yaml.safe_load(plain.read_text()), "verification": {"slew_rate": -1}}))
    assert cli.main(["check", str(bad)]) == 2
    assert "verification.slew_rate" in capsys.readouterr().err
    g = {s: tmp_path / f"{s.stem}.json" for s in (plain, slewed)}
    for s in (plain, slewed):
        assert cli.main(["synth", str(s), "--out", str(g[s])]) == 0
    gains = json.loads(g[slewed].read_text())["gains"]
    assert (gains["Kp"], gains["Ki"]) == pytest.approx(_toy_gains(0.01, 0.2, 3.0), rel=1e-12)

    # the simulated response: the applied command moves at most slew_rate T per sample, and is the
    # limiter's recursion on the controller's command
    loaded = spec.load_spec(slewed)
    sol = ToyPI()._run(loaded, gains)
    expect, out = [], 0.0
    for u in sol.u_command.tolist():
        out = min(max(u, out - 2.0 * 0.01), out + 2.0 * 0.01)
        expect.append(out)
    np.testing.assert_allclose(sol.u, expect, rtol=0, atol=1e-15)
    assert np.abs(np.diff(sol.u)).max() <= 2.0 * 0.01 * (1 + 1e-12)
    assert not np.allclose(sol.u, sol.u_command)

    # verify and sweep read it from the spec: the responses differ from the plain spec's
    finals = []
    for s in (plain, slewed):
        assert cli.main(["verify", str(s), "--gains", str(g[s])]) == 0
        finals.append(capsys.readouterr().out)
        sw = tmp_path / f"{s.stem}.parquet"
        argv = ["sweep", str(s), "--gains", str(g[s]), "--vary", "plant.tau=0.15:0.25:2", "--workers", "1"]
        assert cli.main([*argv, "--out", str(sw)]) == 0
    assert finals[0] != finals[1]
    import pandas as pd

    a, b = pd.read_parquet(tmp_path / "toy.parquet"), pd.read_parquet(tmp_path / "slewed.parquet")
    cols = ["steady_state_error", "peak_effort"]
    assert len(a) == len(b) == 2 and not np.allclose(a[cols].to_numpy(), b[cols].to_numpy())
    rep = tmp_path / "r.html"
    assert (
        cli.main(["report", str(slewed), "--gains", str(g[slewed]), "--out", str(rep), "--workers", "1"]) == 0
    )

    # diagnose names each effect on a record of the closed-form loop made with it
    cases = {
        "slew_rate": (_closed_form_record(tmp_path / "slew.csv", slew=2.0), 2.0),
        "time_constant": (_closed_form_record(tmp_path / "tau.csv", tau=0.28), 0.28 / 0.2),
    }
    for name, (record, value) in cases.items():
        out, upd = tmp_path / f"{name}.json", tmp_path / f"{name}.yaml"
        argv = ["diagnose", str(plain), "--gains", str(g[plain]), "--data", str(record), "--out", str(out)]
        assert cli.main([*argv, "--updated-spec", str(upd)]) == 0, capsys.readouterr().err
        d = json.loads(out.read_text())
        named = {m["name"]: m for m in d["missing_effects"]}
        assert set(named) == {name}, d["verdict"]
        assert list(named[name]["parameters"].values()) == [pytest.approx(value, rel=0.02)]
        if name == "time_constant":  # the bundled time_scale fits the same: a look-alike, ranked after it
            (amb,) = d["ambiguous"]
            assert [e.split("[")[0] for e in amb["effects"]] == ["time_constant", "time_scale"]
    # the updated spec states the fitted slew limit in its verification section
    assert spec.load_spec(tmp_path / "slew_rate.yaml").verification.slew_rate == pytest.approx(2.0, rel=0.05)
