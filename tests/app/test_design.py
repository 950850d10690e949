"""The typed design: ``synth`` returns one frozen Design per method, its JSON reads back into the same
type, and a gains file whose structure does not fit the spec is refused by every command reading it."""

from __future__ import annotations

import json

import pytest
import yaml

from servosynth import methods
from servosynth.cli import main
from servosynth.design import Design, Gains
from servosynth.io import dumps_json, load_design
from servosynth.spec import parse_spec
from tests.support import light_example

DATA = light_example("kim_flexible_joint")
DATA["method"]["n_starts"] = 1


@pytest.fixture(scope="module")
def kim():
    """(spec, its design) of Kim's joint, one IPOPT start."""
    spec = parse_spec(DATA)
    return spec, methods.get("delayed_output_lq").synth(spec)


def _files(tmp_path, design_json: dict):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(DATA, sort_keys=False))
    gains = tmp_path / "gains.json"
    gains.write_text(dumps_json(design_json))
    return spec, gains


def _stderr_lines(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def test_the_json_reads_back_into_the_same_type(kim):
    spec, design = kim
    assert type(design).__name__ == "KimDesign" and design.structure.T == spec.sample_time
    back = Design.from_json(json.loads(dumps_json(design.to_json())))
    assert type(back) is type(design)
    assert back.structure == design.structure and back.gains == design.gains
    assert back.solver == design.solver and back.linear_step == design.linear_step
    assert back.to_json() == json.loads(dumps_json(design.to_json()))
    with pytest.raises(ValueError, match="frozen"):
        design.cost = 0.0


def test_the_json_keys_are_the_contract(kim):
    _, design = kim
    j = design.to_json()
    common = ["method", "gains", "cost", "spectral_radius", "spectral_radius_meaning", "status", "outcome"]
    assert list(j)[: len(common)] == common
    assert j["structure"] == {
        "T": 0.05,
        "h": 2,
        "n_delays": 3,
        "integrators": 2,
        "delays_samples": [0, 2, 4, 6],
    }
    assert list(j)[-1] == "failure" and j["outcome"] == "requirement_failed"
    assert "plant_set" not in j and "pareto" not in j  # the plain LQ design has no plant set


def test_load_design_gives_a_design_for_synth_json_and_gains_for_a_hand_written_file(kim, tmp_path):
    spec, design = kim
    spec_path, path = _files(tmp_path, design.to_json())
    loaded = load_design(path, spec)
    assert type(loaded) is type(design) and loaded.structure == design.structure
    hand = tmp_path / "hand.json"
    hand.write_text(json.dumps({"gains": design.gains}))
    g = load_design(hand, spec)
    assert isinstance(g, Gains) and g.structure == design.structure and g.gains == design.gains


@pytest.mark.parametrize(
    "field, value, line",
    [
        ("T", 0.01, "structure.T: 0.01 s, but the spec's sample_time is 0.05 s"),
        ("h", 3, "structure.h: 3, but the spec's method.h is 2"),
        ("integrators", 1, "structure.integrators: 1, but the spec's method.integrators is 2"),
    ],
)
@pytest.mark.parametrize("cmd", ("verify", "tune-limit-cycle", "report", "sweep", "diagnose"))
def test_every_command_refuses_gains_of_another_structure(kim, tmp_path, capsys, cmd, field, value, line):
    _, design = kim
    j = design.to_json()
    j["structure"][field] = value
    spec, gains = _files(tmp_path, j)
    out = tmp_path / "out.json"
    argv = {
        "verify": ["verify", spec, "--gains", gains, "--out", out],
        "tune-limit-cycle": ["tune-limit-cycle", spec, "--gains", gains, "--out", out],
        "report": ["report", spec, "--quick", "--gains", gains, "--out", tmp_path / "out.html"],
        "sweep": ["sweep", spec, "--gains", gains, "--vary", "friction_scale=0.5:1:2", "--out", out],
        "diagnose": [
            "diagnose",
            spec,
            "--gains",
            gains,
            "--data",
            "examples/discrepancy/run.csv",
            "--out",
            out,
        ],
    }[cmd]
    assert main([str(a) for a in argv]) == 2
    assert _stderr_lines(capsys) == [f"servosynth: error: {gains}: {line}"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("out")]


def test_a_synth_json_of_another_method_is_refused(kim, tmp_path, capsys):
    _, design = kim
    j = {**design.to_json(), "method": "robust_deterministic"}
    spec, gains = _files(tmp_path, j)
    assert main(["verify", str(spec), "--gains", str(gains)]) == 2
    wrong = "method: 'robust_deterministic', but the spec's method is 'delayed_output_lq'"
    assert _stderr_lines(capsys) == [f"servosynth: error: {gains}: {wrong}"]


def test_a_synth_json_missing_a_design_field_is_refused_naming_it(kim, tmp_path, capsys):
    _, design = kim
    j = design.to_json()
    del j["solver"]["status"]
    spec, gains = _files(tmp_path, j)
    assert main(["verify", str(spec), "--gains", str(gains)]) == 2
    assert _stderr_lines(capsys) == [f"servosynth: error: {gains}: solver.status: required key missing"]


def test_a_gains_file_without_a_structure_takes_the_specs(tmp_path):
    """A Kang synth JSON as the code before the typed design wrote it (no ``structure`` key)."""
    data = light_example("kang_scara")
    spec = parse_spec(data)
    method = methods.get("robust_deterministic")
    names = method.gain_names(spec)
    old = {
        "method": "robust_deterministic",
        "gains": dict.fromkeys(names, 1.0),
        "status": "design complete",
        "outcome": "ok",
        "success": True,
    }
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    with pytest.raises(Exception, match="riccati_K: required key missing"):
        load_design(path, spec)  # a synth JSON must hold the whole design
    path.write_text(json.dumps({"gains": old["gains"]}))
    g = load_design(path, spec)
    assert g.structure.sample_time == spec.sample_time
    assert g.structure.computational_delay == spec.method.computational_delay


def test_plant_set_checks_are_reported_by_the_specs_requirement_names():
    """The synthesis layer names a plant's checks by the spec's requirements; the design's requirements
    are each at its worst plant (the largest peak, the smallest margin)."""
    from servosynth.methods.delayed_output_lq.problems import LabelledChecks, worst_requirements
    from servosynth.spec_base import Requirements
    from servosynth.synthesis.plant_set_design import RequirementCheck

    reports = [
        LabelledChecks(
            label,
            {
                "spectral_radius": RequirementCheck(rho, 0.99, True),
                "max_sensitivity": RequirementCheck(ms, 1.6, ms <= 1.6),
                "min_gain_margin_db": RequirementCheck(gm, 6.0, gm >= 6.0, "min"),
            },
        )
        for label, rho, ms, gm in (("light", 0.9, 1.4, 9.0), ("heavy", 0.95, 1.7, 5.0))
    ]
    req = worst_requirements(reports)
    assert list(req) == ["spectral_radius", "max_sensitivity", "min_gain_margin_db"]
    assert set(req) - {"spectral_radius"} <= set(Requirements.model_fields)
    assert (req["max_sensitivity"].value, req["max_sensitivity"].passed) == (1.7, False)
    assert (req["min_gain_margin_db"].value, req["min_gain_margin_db"].passed) == (5.0, False)
    assert "heavy" in req["min_gain_margin_db"].note and "lower limit" in req["min_gain_margin_db"].note


def test_plant_set_members_keep_the_jsons_quantity_names():
    """``plant_set[].requirements`` of the synth JSON names margin checks by the quantity
    (``sensitivity_peak``, ``gain_margin_db``, ``phase_margin_deg``), as it always has."""
    from types import SimpleNamespace

    from servosynth.methods.delayed_output_lq.method import _member
    from servosynth.synthesis.plant_set_design import RequirementCheck

    report = SimpleNamespace(
        label="nominal",
        parameters={},
        cost=1.0,
        spectral_radius=0.9,
        predicted_limit_cycle=None,
        margins={},
        requirements={
            "overshoot": RequirementCheck(0.1, 0.2, True),
            "max_sensitivity": RequirementCheck(1.4, 1.6, True),
            "min_gain_margin_db": RequirementCheck(9.0, 6.0, True, "min"),
            "min_phase_margin_deg": RequirementCheck(50.0, 45.0, True, "min"),
        },
    )
    assert list(_member(report).requirements) == [
        "overshoot",
        "sensitivity_peak",
        "gain_margin_db",
        "phase_margin_deg",
    ]


def test_the_plant_set_is_built_from_the_spec_section():
    """Variants of a linear plant (the nominal first, default labels) and a parameter's scale of a
    bundled one, as PlantSet's constructors make them."""
    import numpy as np

    from servosynth.methods.delayed_output_lq.problems import plant_set
    from tests.support import example_data

    data = example_data("dc_motor_servo")
    data["method"]["plant_set"] = {"variants": [{"label": "J +30 %", "B": [0.0, 192.3]}, {"B": [0.0, 357.1]}]}
    ps = plant_set(parse_spec(data))
    assert ps.labels == ("nominal", "J +30 %", "variant 2") and ps.nominal == 0
    assert [float(p.B[1, 0]) for p in ps.plants] == [250.0, 192.3, 357.1]
    assert np.array_equal(ps.plants[1].A, ps.plants[0].A) and ps.plants[1].friction == ps.plants[0].friction
    ps = plant_set(parse_spec(light_example("kim_robust")))
    assert [p["J"] for p in ps.parameters] == pytest.approx([0.15, 0.225, 0.3])
    assert ps.nominal == 2  # the spec's own J
