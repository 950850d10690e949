"""Adding a plant or a method is one class and one registration line: a toy pair runs every command.

The toy plant is a first-order speed loop (a motor with a time constant and Coulomb friction), the toy
method a sampled proportional-integral law whose gains place the closed-loop pole. Neither is known to
the command line, the report or the sweep; they work because those only ask the objects.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pytest
import yaml
from pydantic import Field

from servosynth import cli, methods, plant_specs, spec
from servosynth.blocks import Section, table
from servosynth.methods.base import Method
from servosynth.plant_specs.base import PlantSpec
from servosynth.plants import FrictionElement, LinearPlant
from servosynth.plants.parameters import Parameter, Role
from servosynth.results import DesignResult, Outcome, Requirement, VerificationResult
from servosynth.spec_base import StrictModel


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


class ToyGainSpec(StrictModel):
    kind: Literal["toy_pi"]
    pole: float = Field(0.9, gt=0, lt=1, description="closed-loop pole of the sampled loop")


class ToyPI(Method):
    kind = "toy_pi"
    title = "a toy PI law by pole placement"
    Spec = ToyGainSpec
    plants = ("toy_speed_loop",)
    requirements = frozenset({"overshoot"})

    def gain_names(self, spec):
        return ("Kp", "Ki")

    def controller(self, spec, gains):
        return _PI(spec.sample_time, gains["Kp"], gains["Ki"])

    def synth(self, spec):
        p = spec.plant
        a = math.exp(-spec.sample_time / p.tau)
        b = p.gain * (1 - a)
        Kp = (a - spec.method.pole) / b  # deadbeat-free first-order placement, integral slow
        return DesignResult(
            self.kind,
            {"Kp": Kp, "Ki": 0.2 * Kp / p.tau},
            "placed",
            Outcome.OK,
            True,
            None,
            abs(a - b * Kp),
            "pole of the proportional loop",
            control_law="u = Kp e + Ki ∫e",
        )

    def summary(self, design):
        return f"toy PI: Kp {design.gains['Kp']:.4g}, Ki {design.gains['Ki']:.4g}"

    def _run(self, spec, gains):
        from servosynth.verification.references import Step
        from servosynth.verification.sampled import simulate

        return simulate(
            spec.plant.build(),
            self.controller(spec, gains),
            Step(1.0),
            3.0,
            loop=spec.verification.loop_options(),
        )

    def verify(self, spec, gains):
        sol = self._run(spec, gains)
        over = max(float(sol.y.max()) - 1.0, 0.0)
        req = {"stable": Requirement(None, None, bool(np.all(np.isfinite(sol.y))))}
        if spec.requirements.overshoot is not None:
            req["overshoot"] = Requirement.upper(over, spec.requirements.overshoot)
        return VerificationResult(self.kind, dict(gains), req, extra={"final": float(sol.y[-1])})

    def verify_summary(self, result):
        return f"toy verify: final {result.extra['final']:.4g}"

    def evaluate_point(self, spec, gains, options):
        sol = self._run(spec, gains)
        return {
            "stable": True,
            "limit_cycle_amplitude": 0.0,
            "steady_state_error": abs(1 - float(sol.y[-1])),
            "overshoot": max(float(sol.y.max()) - 1.0, 0.0),
            "peak_effort": float(np.abs(sol.u).max()),
        }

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
    # a method without the action: one clear line, exit 2
    assert cli.main(["tune-limit-cycle", str(s), "--gains", str(g), "--out", str(tmp_path / "t.json")]) == 2
    assert "has no tune-limit-cycle step" in capsys.readouterr().err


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
