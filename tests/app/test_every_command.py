"""Every command on plants we did not bundle: a DC-motor servo and a two-mass drive written as linear specs.

The first release's lesson: a user's own ``linear`` plant failed ``report``, ``verify`` and
``tune-limit-cycle``. Each command runs here through the real command line and its output is read.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from tests.support import LINEAR_EXAMPLES, example_data, run_cli


@pytest.fixture(scope="module", params=LINEAR_EXAMPLES)
def designed(request, tmp_path_factory):
    """(name, spec file, synth JSON) of a linear example, synthesised once per module."""
    name = request.param
    tmp = tmp_path_factory.mktemp(name)
    data = example_data(name)
    data["method"]["n_starts"] = 2
    spec = tmp / f"{name}.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp / "gains.json"
    res = run_cli("synth", spec, "--out", out)
    assert res.returncode in (0, 1), res.stderr  # 1 only for a named failed requirement
    g = json.loads(out.read_text())
    if res.returncode == 1:
        assert g["outcome"] == "requirement_failed" and g["failure"] in res.stderr
    assert g["success"] and g["status"] == "Solve_Succeeded", g["status"]
    return name, spec, out, g


@pytest.mark.slow
def test_check_and_synth(designed):
    name, spec, _, g = designed
    res = run_cli("check", spec)
    assert res.returncode == 0 and "plant linear" in res.stdout
    n = len(example_data(name)["plant"]["A"])
    m = example_data(name)["method"]
    assert len(g["gains"]) == m["n_delays"] + 1 + m["integrators"]
    assert g["spectral_radius"] < 1.0
    assert g["spectral_radius_meaning"]
    assert "xi1(k+1) = xi1(k) + T (y(k) - r(k))" in g["control_law"]
    assert g["structure"]["T"] == example_data(name)["sample_time"] and n > 0


@pytest.mark.slow
def test_verify_predicts_at_each_named_friction_element(designed, tmp_path):
    name, spec, gains, g = designed
    out = tmp_path / "verify.json"
    res = run_cli("verify", spec, "--gains", gains, "--out", out)
    v = json.loads(out.read_text())
    assert res.returncode == (0 if v["passed"] else 1), res.stderr
    assert "internal error" not in res.stderr
    assert v["requirements"]["stable"]["pass"]
    names = {f["name"] for f in example_data(name)["plant"]["friction"]}
    assert {p["element"] for p in v["limit_cycle"]["predicted"]} <= names
    assert v["simulation"]["n_friction_events"] > 0  # the friction elements act


@pytest.mark.slow
def test_tune_limit_cycle_on_any_structure(designed, tmp_path):
    _, spec, gains, g = designed
    out = tmp_path / "tuned.json"
    res = run_cli("tune-limit-cycle", spec, "--gains", gains, "--out", out)
    assert res.returncode in (0, 1), res.stderr
    t = json.loads(out.read_text())
    names = list(g["gains"])
    n_int = g["structure"]["integrators"]
    assert t["free"] == [names[0], *names[-n_int:]]  # y(k)'s gain and the integrator gains
    assert t["predicted_M1"]["after"] <= t["predicted_M1"]["before"] + 1e-12


@pytest.mark.slow
def test_report_without_quick(designed, tmp_path):
    name, spec, gains, _ = designed
    out = tmp_path / f"{name}.html"
    res = run_cli("report", spec, "--gains", gains, "--out", out)
    assert res.returncode == 0, res.stderr
    text = out.read_text()
    for title in ("Plant", "Design result", "Requirement checklist", "Robustness summary"):
        assert f">{title}</h2>" in text
    assert "paper" not in text.lower().split("robustness summary")[0].split("design result")[1]
    assert "friction_scale" in text  # the default grid comes from the plant's own factors
    assert "M (N·m)" in text  # friction torque amplitude in N·m, volts only where the plant has them


@pytest.mark.slow
def test_sweep_with_the_plants_factors(designed, tmp_path):
    import pandas as pd

    _, spec, gains, _ = designed
    res = run_cli("sweep", spec, "--list-factors")
    assert res.returncode == 0 and "friction_scale" in res.stdout and "load_inertia_scale" in res.stdout
    out = tmp_path / "s.parquet"
    res = run_cli(
        "sweep",
        spec,
        "--gains",
        gains,
        "--vary",
        "friction_scale=0:2:2",
        "--vary",
        "load_inertia_scale=1:1.2:2",
        "--out",
        out,
        "--workers",
        "1",
    )
    assert res.returncode == 0, res.stderr
    f = pd.read_parquet(out)
    assert len(f) == 4 and (f["error"] == "").all()
    # no friction: no limit cycle and no step error (integral action)
    nofric = f[f["friction_scale"] == 0]
    step = example_data(spec.stem)["verification"]["step"]
    assert (nofric["limit_cycle_amplitude"] == 0).all()
    assert (nofric["steady_state_error"] < 1e-5 * step).all()  # the slowest mode's residue in the tail
    res = run_cli("sweep", spec, "--gains", gains, "--vary", "mu_scale=1:2:2", "--out", out)
    assert res.returncode == 2 and "factors:" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow
def test_diagnose_runs_on_a_record(designed, tmp_path):
    """The command path only (the discrepancy tests judge diagnoses on independent records)."""
    from servosynth import methods
    from servosynth.spec import load_spec
    from servosynth.verification.references import Step
    from servosynth.verification.sampled import simulate

    _, spec_path, gains, g = designed
    spec = load_spec(spec_path)
    c = methods.get(spec.method.kind).controller(spec, g["gains"])
    loop = spec.verification.loop_options().replace(sensor_noise=1e-4)  # nothing hidden: the path only
    sol = simulate(spec.plant.build(), c, Step(spec.verification.step), 2.0, loop=loop)
    csv = tmp_path / "run.csv"
    rows = "\n".join(
        f"{t:.6f},{r:.6f},{y:.9f},{u:.9f}"
        for t, r, y, u in zip(sol.t, sol.r, sol.y_measured, sol.u_command, strict=True)
    )
    csv.write_text("t,r,y,u\n" + rows + "\n")
    out = tmp_path / "d.json"
    res = run_cli("diagnose", spec_path, "--gains", gains, "--data", csv, "--out", out)
    assert res.returncode in (0, 1), res.stderr
    d = json.loads(out.read_text())
    assert np.isfinite(d["rms_before"]) and d["verdict"]
    assert d["missing_effects"] == [], d["verdict"]
