"""Robust, requirement- and limit-cycle-aware synthesis through the command line.

The synthesis layer is held in tests/synthesis/test_plant_set_design.py; here the spec fields
(method.plant_set, max_limit_cycle_amplitude, limit_cycle_element, objective, pareto), the JSON contract
(plant_set, verdict, binding, pareto) and the exit codes, on the bundled examples/kim_robust.yaml and on a
user's linear plant.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from tests.support import example_data, run_cli


@pytest.fixture(scope="module")
def kim_robust(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    data = example_data("kim_robust")
    data["method"].update(n_starts=2, pareto=0)
    spec = tmp / "kim_robust.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp / "robust.json"
    res = run_cli("synth", spec, "--out", out, "--pareto", "3")
    return res, spec, out, json.loads(out.read_text())


@pytest.mark.slow
def test_robust_design_meets_every_requirement_at_every_plant(kim_robust):
    res, _, _, d = kim_robust
    assert res.returncode == 0, res.stderr
    assert d["outcome"] == "ok" and d["feasible"] and not d["compromise"]
    assert d["status"] == "Solve_Succeeded"
    members = d["plant_set"]
    assert [p["parameters"]["J"] for p in members] == pytest.approx([0.15, 0.225, 0.3], rel=1e-12)
    for p in members:
        for name in ("overshoot", "settling_time", "predicted_limit_cycle_amplitude", "spectral_radius"):
            q = p["requirements"][name]
            assert q["pass"] and q["value"] <= q["limit"] * (1 + 1e-9), (p["label"], name, q)
        assert p["predicted_limit_cycle"]["M1"] <= 0.018 * (1 + 1e-9)
        assert set(p) >= {"label", "parameters", "cost", "spectral_radius", "predicted_limit_cycle"}
    # examples/kim_robust.md's design, to the solver's tolerance (KKT point, ‖∇L‖ < 1e-8)
    ours = [4.021, 1.139, 0.1329, 0.3746, 6.172, 12.13]
    assert [d["gains"][f"K{i}"] for i in range(1, 7)] == pytest.approx(ours, rel=2e-3)
    assert d["cost"] == pytest.approx(211.71, rel=1e-4)
    assert d["worst_plant"] == members[-1]["label"]  # the nominal J = 0.3 is the worst case
    # the summary requirement of each name is its worst plant's
    assert d["requirements"]["overshoot"]["value"] == pytest.approx(
        max(p["requirements"]["overshoot"]["value"] for p in members)
    )
    assert {b["requirement"] for b in d["binding"]} >= {"predicted_limit_cycle_amplitude"}


def test_pareto_front_from_the_command_line(kim_robust):
    _, _, _, d = kim_robust
    front = d["pareto"]
    assert len(front) == 3 and front[0]["M1_bound"] is None
    cost = [p["objective_value"] for p in front]
    m1 = [p["worst_M1"] for p in front]
    assert cost == sorted(cost) and m1 == sorted(m1, reverse=True)  # less limit cycle costs more
    assert front[0]["worst_M1"] == pytest.approx(0.0266, rel=5e-3)  # the cost optimum's M1 (the note)


def test_verify_runs_every_plant_and_reports_the_worst(kim_robust, tmp_path):
    _, spec, gains, _ = kim_robust
    out = tmp_path / "verify.json"
    res = run_cli("verify", spec, "--gains", gains, "--out", out)
    v = json.loads(out.read_text())
    # the nominal loop hunts with a stick-slip cycle of about 6 mV, 2.9 % of the 0.2 V step, so it never
    # stays inside the 2 % settling band: exit 1 naming settling_time, the cycle itself within 10 mV
    assert res.returncode == 1 and "settling_time" in res.stderr
    assert [p["label"] for p in v["plant_set"]] == [
        p["label"] for p in json.loads(gains.read_text())["plant_set"]
    ]
    nominal = next(p for p in v["plant_set"] if p["label"] == v["nominal_plant"])
    assert 0.004 < nominal["limit_cycle"]["amplitude"] < 0.010
    worst = max(p["limit_cycle"]["amplitude"] for p in v["plant_set"])
    assert v["requirements"]["limit_cycle_amplitude"]["value"] == pytest.approx(worst)
    assert v["requirements"]["limit_cycle_amplitude"]["pass"]


@pytest.mark.slow
def test_conflicting_requirements_give_the_best_compromise_and_exit_1(tmp_path):
    data = example_data("dc_motor_servo")
    # settled within two samples with no overshoot: beyond a two-delay output feedback
    data["requirements"] = {"overshoot": 0.01, "settling_time": 2 * data["sample_time"]}
    data["method"].update(n_starts=1, max_spectral_radius=0.96)
    spec = tmp_path / "dc.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "g.json"
    res = run_cli("synth", spec, "--out", out)
    d = json.loads(out.read_text())
    assert res.returncode == 1, res.stderr
    assert d["outcome"] == "requirement_failed" and not d["feasible"] and d["compromise"]
    assert d["status"] == "Solve_Succeeded"  # the elastic problem's optimum: a certified compromise
    failing = {k for k, q in d["requirements"].items() if not q["pass"]}
    assert failing and failing <= {b["requirement"] for b in d["binding"]}
    assert "not a proof" in d["verdict"] and d["failure"] == d["verdict"]
    assert d["failure"] in res.stderr


@pytest.mark.slow
def test_a_linear_plant_over_its_inertia_range(tmp_path):
    data = example_data("dc_motor_servo")
    data["method"].update(
        n_starts=2, plant_set={"parameter": "inertia_scale.bearing", "scale": [0.7, 1.3], "n": 3}
    )
    spec = tmp_path / "dc.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "g.json"
    res = run_cli("synth", spec, "--out", out)
    d = json.loads(out.read_text())
    assert res.returncode == 0, res.stderr
    assert len(d["plant_set"]) == 3 and all(
        q["pass"] for p in d["plant_set"] for q in p["requirements"].values()
    )
    assert d["requirements"]["settling_time"]["value"] <= 0.5


def test_a_bad_plant_set_is_one_line_exit_2(tmp_path):
    data = example_data("dc_motor_servo")
    data["method"]["plant_set"] = {"parameter": "J", "scale": [0.5, 1.0]}
    spec = tmp_path / "dc.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    res = run_cli("check", spec)
    assert res.returncode == 2 and "method.plant_set" in res.stderr and "inertia_scale.bearing" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


# ------------------------------------------------------- a new user's review: --pareto, elements, active


def _example_spec(tmp_path, name: str, **method) -> Path:
    """``examples/<name>.yaml`` with ``method`` fields replaced, written to ``tmp_path``."""
    data = example_data(name)
    data["method"].update(method)
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    return spec


@pytest.mark.slow
def test_pareto_on_the_dc_motor_writes_a_front_not_a_zero_bound(tmp_path):
    """``synth --pareto 3`` on a loop whose least-M1 end predicts no cycle: never a bound "M1 <= 0"
    (it was "requirements.max_limit_cycle_amplitude must be positive, got 0.0", exit 1, no JSON)."""
    spec, out = _example_spec(tmp_path, "dc_motor_servo", n_starts=2), tmp_path / "p.json"
    res = run_cli("synth", spec, "--pareto", "3", "--out", out)
    assert res.returncode == 0, res.stderr
    d = json.loads(out.read_text())
    front = d["pareto"]
    assert front[0]["M1_bound"] is None and all(p["M1_bound"] > 0 for p in front[1:])
    if len(front) < 3:  # a front cut short says why, in the JSON and on the screen
        assert d["pareto_note"] and f"pareto: {d['pareto_note']}" in res.stdout


def test_a_failed_design_still_writes_its_json(tmp_path, monkeypatch, capsys):
    """Exit 1 for a design that raised (no gains at all) still writes --out, as the exit-code table says."""
    from servosynth import cli
    from servosynth.errors import DesignFailure
    from servosynth.methods.delayed_output_lq import DelayedOutputLQ

    def fail(self, spec):
        raise DesignFailure("found no start gains that keep every plant of the set stable")

    monkeypatch.setattr(DelayedOutputLQ, "synth", fail)
    spec, out = _example_spec(tmp_path, "dc_motor_servo"), tmp_path / "g.json"
    assert cli.main(["synth", str(spec), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["servosynth: design failed: found no start gains that keep every plant of the set stable"]
    d = json.loads(out.read_text())
    assert d["outcome"] == "infeasible" and d["success"] is False and d["gains"] == {}
    assert d["failure"] == "found no start gains that keep every plant of the set stable"


@pytest.mark.slow
def test_pareto_on_two_friction_elements_bounds_the_worst(tmp_path):
    """The two-mass drive has motor and load friction: --pareto works without naming one (it was
    "has 2 friction elements; name the one to cut at", exit 1)."""
    spec, out = _example_spec(tmp_path, "two_mass_drive", n_starts=2), tmp_path / "p.json"
    res = run_cli("synth", spec, "--pareto", "3", "--out", out)
    assert res.returncode == 0, res.stderr
    assert json.loads(out.read_text())["pareto"]


@pytest.mark.slow
def test_a_limit_cycle_bound_holds_at_every_friction_element(tmp_path):
    """Kim's joint, no limit_cycle_element: the bound is on the worst element's predicted M1 (the motor's
    0.0298 V at the cost optimum, the load's about 0.005 V), and the binding row names the element."""
    spec = _example_spec(tmp_path, "kim_flexible_joint", max_limit_cycle_amplitude=0.025, n_starts=1)
    assert run_cli("check", spec).returncode == 0
    out = tmp_path / "g.json"
    res = run_cli("synth", spec, "--out", out)
    assert res.returncode == 0, res.stderr
    d = json.loads(out.read_text())
    lc = d["plant_set"][0]["predicted_limit_cycle"]
    assert lc["element"] == "motor" and lc["M1"] <= 0.025
    assert {"requirement": "predicted_limit_cycle_amplitude", "where": "motor friction"}.items() <= next(
        b for b in d["binding"] if b["requirement"] == "predicted_limit_cycle_amplitude"
    ).items()


@pytest.mark.slow
def test_an_unknown_limit_cycle_element_or_no_friction_is_bad_input(tmp_path):
    spec = _example_spec(tmp_path, "two_mass_drive", limit_cycle_element="gearbox")
    for cmd in (("check", spec), ("synth", spec, "--pareto", "2")):
        res = run_cli(*cmd)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert "method.limit_cycle_element" in res.stderr and "load, motor" in res.stderr
    data = example_data("dc_motor_servo")
    del data["plant"]["friction"]
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    res = run_cli("synth", spec, "--pareto", "2")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "--pareto" in res.stderr and "method.pareto" in res.stderr and "no Coulomb friction" in res.stderr


@pytest.mark.slow
def test_a_bound_is_active_only_at_its_limit(tmp_path):
    """The DC motor's radius 0.958 under the bound 0.961 is slack however small its interior-point
    multiplier (1.3e-6 there); the two-mass drive's sits on its bound."""
    for name, active in (("dc_motor_servo", False), ("two_mass_drive", True)):
        spec, out = _example_spec(tmp_path, name, n_starts=2), tmp_path / f"{name}.json"
        res = run_cli("synth", spec, "--out", out)
        assert res.returncode == 0, res.stderr
        d = json.loads(out.read_text())
        gap = 1 - d["spectral_radius"] / d["max_spectral_radius"]
        assert d["constraint_active"] is active and (gap < 1e-4) is active, gap
        assert any(b["requirement"] == "spectral_radius" for b in d["binding"]) is active
        line = next(ln for ln in res.stdout.splitlines() if ln.strip().startswith("spectral radius"))
        assert line.endswith(", active)") is active, line
