"""Commands and behaviours the other modules leave untested, each through the real command line with
its values asserted: ``tune-limit-cycle`` (and its method), Kang's μ* by simulation from ``synth``,
``report --sweep FILE --format md``, the Kang and Nikolić reports, and ``schema``.

Tolerances as in test_verdicts (stated beside each pin); a paper's or a note's number is compared
separately, at its printed precision (support.rounds_to).
"""

from __future__ import annotations

import json
import math
import re

import pytest

from tests.support import EXAMPLES, example_data, rounds_to, run_cli

KIM = EXAMPLES / "kim_flexible_joint.yaml"
PNG = b"\x89PNG\r\n\x1a\n"


def _gains_file(path, gains: dict):
    path.write_text(json.dumps({"gains": gains}))
    return path


def _one_line_error(res, *words):
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for w in words:
        assert w in lines[0], lines[0]


# -------------------------------------------------------------------------------- tune-limit-cycle


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """``tune-limit-cycle`` of the Kim example from the eq (11) gains (about 10 s)."""
    tmp = tmp_path_factory.mktemp("tune")
    gains = _gains_file(tmp / "eq11.json", example_data("kim_flexible_joint")["paper"]["gains"])
    out = tmp / "tuned.json"
    res = run_cli("tune-limit-cycle", KIM, "--gains", gains, "--out", out)
    return res, json.loads(out.read_text())


@pytest.mark.slow
def test_tune_limit_cycle_readjusts_eq11(tuned):
    res, t = tuned
    assert res.returncode == 0, res.stderr
    assert t["success"] is True and t["status"] == "Optimization terminated successfully."
    eq11 = example_data("kim_flexible_joint")["paper"]["gains"]
    assert t["initial_gains"] == eq11
    assert t["free"] == ["K1", "K5", "K6"]
    g = t["gains"]
    # Nelder-Mead (xatol 1e-4) on an exact penalty stops on the ridge of two active constraints:
    # the gains to 1e-3 (a 1e-3 change moves the simulated amplitude by 1e-3 relative, M1 by 2e-4)
    assert [g["K1"], g["K5"], g["K6"]] == pytest.approx([5.903188, 12.91737, 22.00184], abs=1e-3)
    assert {k: g[k] for k in ("K2", "K3", "K4")} == {k: eq11[k] for k in ("K2", "K3", "K4")}
    assert sorted(t["active_constraints"]) == ["overshoot", "spectral_radius"]
    assert t["max_spectral_radius"] == pytest.approx(math.exp(-4 * 0.05 / 5.0), rel=1e-12)
    after = t["linear"]["after"]
    assert t["max_spectral_radius"] - 1e-6 <= after["spectral_radius"] <= t["max_spectral_radius"] + 1e-9
    assert 0.2 - 1e-5 <= after["overshoot"] <= 0.2 + 1e-9  # on the 20 % constraint
    assert after["settling_time"] == pytest.approx(4.268, abs=0.02) and after["settling_time"] <= 5.0
    # before: eq (11) as verify and the DF tests see it (exact linear algebra, exact simulator)
    assert t["linear"]["before"]["overshoot"] == pytest.approx(0.2814110, rel=1e-6)
    assert t["friction_element"] == "motor"
    assert t["predicted_M1"]["before"] == pytest.approx(0.03920708, rel=1e-6)
    assert t["predicted_M1"]["after"] == pytest.approx(0.01363554, rel=1e-3)
    sim = t["simulated"]  # 90 s runs of the 0.2 V step
    assert sim["before"] == {"present": True, "amplitude": pytest.approx(0.01909804, rel=1e-6)}
    assert sim["after"]["present"] is True
    assert sim["after"]["amplitude"] == pytest.approx(0.007601467, rel=5e-3)
    # the paper's hand-tuned L3 (eq 18) on the same criteria: smaller hunt, but it breaks ρ and settling
    l3 = t["paper_L3"]
    assert l3["gains"] == example_data("kim_flexible_joint")["paper"]["table1"]["L3"]["gains"]
    assert l3["predicted_M1"] == pytest.approx(0.01452462, rel=1e-6)
    assert l3["simulated"]["amplitude"] == pytest.approx(0.005055243, rel=1e-6)
    assert l3["spectral_radius"] == pytest.approx(0.9753375, rel=1e-6)
    assert l3["spectral_radius"] > t["max_spectral_radius"]
    assert l3["settling_time"] == pytest.approx(5.430147, rel=1e-5)
    assert "predicted M1 (motor friction): 0.0392 -> 0.0136" in res.stdout
    assert "simulated amplitude: 0.0191 -> 0.0076" in res.stdout
    assert "active constraints: spectral_radius, overshoot" in res.stdout


@pytest.mark.slow
def test_tune_limit_cycle_against_the_notes(tuned):
    """examples/kim_flexible_joint.md states the readjustment; each printed number is ours rounded."""
    _, t = tuned
    note = " ".join((EXAMPLES / "kim_flexible_joint.md").read_text().split())
    m = re.search(
        r"takes eq \(11\) to K1 = (\S+), K5 = (\S+), K6 = (\S+?): predicted M1 (\S+) → (\S+) V, "
        r"simulated \([^)]*\) (\S+) → (\S+) V",
        note,
    )
    assert m, "the note's tune-limit-cycle sentence was reworded: update this test"
    g, p, s = t["gains"], t["predicted_M1"], t["simulated"]
    computed = [g["K1"], g["K5"], g["K6"], p["before"], p["after"]]
    computed += [s["before"]["amplitude"], s["after"]["amplitude"]]
    bad = [(pr, c) for pr, c in zip(m.groups(), computed, strict=True) if not rounds_to(c, pr)]
    assert not bad, f"printed vs computed: {bad}"


def _frictionless_kim(spec_file):
    data = example_data("kim_flexible_joint")
    data["plant"]["parameters"] = {"Fm": 0.0, "F": 0.0}  # valid: both Coulomb levels may be zero
    return spec_file(data)


@pytest.mark.slow
def test_verify_and_tune_without_friction_force(spec_file, tmp_path):
    """Friction elements with zero level: no limit cycle to predict or shrink (was exit 3 in the DF)."""
    spec = _frictionless_kim(spec_file)
    gains = _gains_file(tmp_path / "eq11.json", example_data("kim_flexible_joint")["paper"]["gains"])
    out = tmp_path / "v.json"
    res = run_cli("verify", spec, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip() == "servosynth: requirement failed: overshoot"
    v = json.loads(out.read_text())
    assert v["limit_cycle"]["predicted"] == []
    assert v["limit_cycle"]["simulated"] == {"present": False, "amplitude": 0.0, "omega": None}
    # without friction the continuous loop overshoots as the linear loop does at the samples (28.1 %)
    r = v["requirements"]
    assert r["overshoot"] == {"value": pytest.approx(0.2814110, rel=1e-6), "limit": 0.2, "pass": False}
    assert r["settling_time"]["pass"] is True
    assert r["settling_time"]["value"] == pytest.approx(2.992, abs=0.01)
    out = tmp_path / "t.json"
    res = run_cli("tune-limit-cycle", spec, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr  # nothing to shrink, but the gains still break a requirement
    t = json.loads(out.read_text())
    assert t["gains"] == t["initial_gains"] == example_data("kim_flexible_joint")["paper"]["gains"]
    assert t["predicted_M1"] == {"before": 0.0, "after": 0.0} and t["iterations"] == 0
    assert t["status"].startswith("no stable limit cycle is predicted at any friction element")
    assert t["status"].endswith("but they fail overshoot") and t["success"] is False


def test_tune_limit_cycle_on_an_unstable_loop_says_so_and_exits_1(tmp_path):
    """No limit cycle is predicted about an equilibrium the loop cannot hold: that is no success."""
    g = {k: 1000 * v for k, v in example_data("kim_flexible_joint")["paper"]["gains"].items()}
    gains = _gains_file(tmp_path / "wild.json", g)
    out = tmp_path / "t.json"
    res = run_cli("tune-limit-cycle", EXAMPLES / "kim_flexible_joint.yaml", "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert res.stderr.startswith("servosynth: tune-limit-cycle failed: the linear loop is unstable")
    t = json.loads(out.read_text())
    assert t["success"] is False and t["gains"] == t["initial_gains"]
    assert "the linear loop is unstable with these gains" in t["status"]
    assert t["linear"]["before"]["spectral_radius"] > 1


def test_tune_limit_cycle_needs_a_method_with_that_step(tmp_path):
    from servosynth.methods.robust_deterministic.design import GAIN_NAMES

    spec = EXAMPLES / "kang_scara.yaml"
    gains = _gains_file(tmp_path / "g.json", dict.fromkeys(GAIN_NAMES, 1.0))
    out = tmp_path / "t.json"
    res = run_cli("tune-limit-cycle", spec, "--gains", gains, "--out", out)
    _one_line_error(res, str(spec), "method 'robust_deterministic' has no tune-limit-cycle step")
    assert not out.exists()


# ---------------------------------------------------------------------------------- Kang μ* by sim


@pytest.mark.slow
def test_kang_synth_brackets_mu_star_by_simulation(spec_file, tmp_path, kang_mu_star):
    """``method.mu_star_simulation`` through ``synth``: the Fig. 5 (continuous) design from the bracket
    (5, √30) in one geometric step, the notes' runs at 5, 5.48 and 5.23 μ."""
    from servosynth import methods
    from servosynth.design import Design
    from servosynth.plants.kang_scara import MU_PAPER
    from servosynth.spec import load_spec

    data = example_data("kang_scara")
    c, m = data["paper"]["continuous_design"], data["method"]
    m.update({k: c[k] for k in ("Q", "gamma0", "gamma1", "epsilon", "rho")})
    m.update(computational_delay=0.0, theta2_grid=2)
    m["mu_star_simulation"] = {"lo": 5.0, "hi": math.sqrt(30.0), "steps": 1}
    del data["sample_time"]  # the continuous law
    spec = spec_file(data)
    out = tmp_path / "g.json"
    res = run_cli("synth", spec, "--out", out)
    assert res.returncode == 0, res.stderr
    g = json.loads(out.read_text())
    mid = math.sqrt(5.0 * math.sqrt(30.0))  # 5.2332
    assert g["mu_star_in_units_of_mu"]["simulation"] == [5.0, pytest.approx(mid, rel=1e-12)]
    assert g["mu_star"]["simulation"] == pytest.approx([5.0 * MU_PAPER, mid * MU_PAPER], rel=1e-12)
    runs = g["mu_star_simulation_runs"]
    assert [(k, bad) for k, bad, *_ in runs] == [
        (5.0, False),
        (pytest.approx(math.sqrt(30.0), rel=1e-12), True),
        (pytest.approx(mid, rel=1e-12), True),
    ]
    # the same runs as the verification layer's bisection of the same design (conftest.kang_mu_star)
    assert [r[2] for r in runs] == [r[2] for r in kang_mu_star.runs]
    assert "μ* by simulation: stable at 5 μ, unstable at 5.23 μ" in res.stdout
    # against the paper (stable at 2 μ, unstable at 4 μ): our model is still stable at 5 μ
    rows = methods.get("robust_deterministic").paper_rows(load_spec(spec), Design.from_json(g), {})
    row = next(r for r in rows if r.quantity == "μ*/μ by simulation")
    assert (row.paper, row.servosynth, row.verdict) == ("stable at 2, unstable at 4", "(5, 5.233)", "FAIL")


# ----------------------------------------------------------------------------------------- reports


def _md_sections(text: str) -> dict[str, str]:
    parts = re.split(r"^## (.+)$", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def _md_tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """The Markdown tables of ``text``: (header, rows) with ``\\|`` unescaped."""
    out, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("| ") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):

            def cells(ln):
                return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln)[1:-1]]

            header, rows = cells(lines[i]), []
            i += 2
            while i < len(lines) and lines[i].startswith("| "):
                rows.append(cells(lines[i]))
                i += 1
            out.append((header, rows))
        else:
            i += 1
    return out


def _figures_exist(text: str, where) -> list[str]:
    links = re.findall(r"!\[([^\]]*)\]\(([^)]+)\)", text)
    assert links
    for _, link in links:
        assert (where / link).read_bytes()[:8] == PNG, link
    return [cap for cap, _ in links]


@pytest.mark.slow
def test_report_md_with_a_sweep_file(cli_design, tmp_path):
    """``report --sweep FILE --format md``: the robustness summary is the given Parquet, row by row."""
    import pandas as pd

    _, _, gains = cli_design("kim_flexible_joint")
    sweep = tmp_path / "s.parquet"
    res = run_cli(
        "sweep", KIM, "--gains", gains, "--vary", "friction_scale=0.5:1.5:3", "--workers", "1", "--out", sweep
    )
    assert res.returncode == 0, res.stderr
    frame = pd.read_parquet(sweep)
    out = tmp_path / "report.txt"  # the format from --format, not from the suffix
    res = run_cli(
        "report", KIM, "--gains", gains, "--sweep", sweep, "--format", "md", "--quick", "--out", out
    )
    assert res.returncode == 0, res.stderr
    text = out.read_text()
    assert text.startswith("# servosynth report: Kim flexible-joint drive\n")
    sec = _md_sections(text)["Robustness summary"]
    assert "Sweep given with --sweep." in sec and "Default robustness grid" not in text
    (h1, (summary,)), (h2, rows) = _md_tables(sec)
    assert h1[:3] == ["points", "stable", "unstable"]
    n_st = int(frame["stable"].sum())
    assert summary[:3] == ["3", str(n_st), str(3 - n_st)]
    maxima = ("limit_cycle_amplitude", "steady_state_error", "overshoot", "peak_effort")
    for cell, col in zip(summary[3:], maxima, strict=True):
        assert float(cell) == pytest.approx(frame[col].max(), rel=5e-4)  # printed to 4 digits
    cols = [
        "friction_scale",
        "stable",
        "limit_cycle_amplitude",
        "steady_state_error",
        "overshoot",
        "peak_effort",
    ]
    assert h2 == cols and len(rows) == len(frame) == 3
    for row, rec in zip(rows, frame.to_dict("records"), strict=True):
        assert row[1] == ("yes" if rec["stable"] else "no")
        for cell, col in zip(row, cols, strict=True):
            if col != "stable":
                assert float(cell) == pytest.approx(rec[col], rel=5e-4, abs=1e-12), (col, cell, rec[col])
    # our gains hunt more with more friction; the nominal point is verify's run (test_verdicts: 0.01412)
    amp = frame["limit_cycle_amplitude"].tolist()
    assert amp[1] == pytest.approx(0.01412277, rel=1e-5) and amp[0] < amp[1] < amp[2]
    caps = _figures_exist(text, tmp_path)
    assert "Stability region and limit-cycle amplitude over the sweep" in caps
    assert sorted(p.name for p in (tmp_path / "report_files").iterdir()) == [
        f"fig-{i:02d}.png" for i in range(1, len(caps) + 1)
    ]


def _quick_report(cli_design, name, tmp_path, method_sections):
    """``report SPEC --gains synth.json --quick --out NAME.md`` of light_example(name): (text, sections)."""
    spec, _, gains = cli_design(name)
    out = tmp_path / f"{name}.md"
    res = run_cli("report", spec, "--gains", gains, "--quick", "--out", out)
    assert res.returncode == 0, res.stderr
    text = out.read_text()
    sec = _md_sections(text)
    assert list(sec) == [
        "Spec",
        "Plant",
        "Design result",
        *method_sections,
        "Requirement checklist",
        "Robustness summary",
        "Paper versus servosynth",
    ]
    return text, sec


@pytest.mark.slow
def test_kang_report(cli_design, tmp_path):
    sections = ("Γ-sets and μ*", "Linear versus nonlinear sampled-data responses")
    text, sec = _quick_report(cli_design, "kang_scara", tmp_path, sections)
    design = {
        r[0]: r[1] for h, rows in _md_tables(sec["Design result"]) if h == ["quantity", "value"] for r in rows
    }
    assert design["Γ*"] == "(4.971, ∞)" and design["ρ bound (LMI P)"] == "0.16"
    assert design["μ* by simulation (s)"] == "—"
    (h, digital), *_ = _md_tables(sec["Linear versus nonlinear sampled-data responses"])
    assert dict(digital)["linearised_delay"] == "1.105" and dict(digital)["linear_part_no_delay"] == "0.9855"
    assert "the nonlinear pick-and-place simulations were skipped (`--quick`)" in text
    ((h, rows),) = _md_tables(sec["Paper versus servosynth"])
    assert h == ["quantity", "paper", "servosynth", "tolerance", "verdict", "note"]
    assert [r[:5] for r in rows] == [
        ["μ (s)", "0.000755", "0.000755", "±0.0001 %", "pass"],
        ["Γ* lower end", "5.2", "4.971", "±10 %", "pass"],
        ["μ*/μ by simulation", "(2, 4)", "—", "—", "info"],
    ]
    assert "*2 reproduced within tolerance, 0 not, 1 for information*" in sec["Paper versus servosynth"]
    assert len(_figures_exist(text, tmp_path)) == 3


@pytest.mark.slow
def test_nikolic_report(cli_design, tmp_path):
    sections = ("PID versus PDF: linear and nonlinear responses",)
    text, sec = _quick_report(cli_design, "nikolic_rzryry", tmp_path, sections)
    ((h, req),) = _md_tables(sec["Requirement checklist"])
    assert req == [["overshoot", "design", "0.0009973", "0.001", "pass"]]
    ((h, rows),) = _md_tables(sec["Paper versus servosynth"])
    got = {r[0]: tuple(r[1:5]) for r in rows}
    assert len(got) == len(rows) == 24
    verdicts = {q: v[3] for q, v in got.items()}
    assert {q for q, v in verdicts.items() if v == "FAIL"} == {
        "joint2 PID K_P",
        "joint2 PID K_I",
        "joint2 PID K_D",
        "joint2 PID ω_n",
        "joint3 PID ω_n",
    }
    assert {q for q, v in verdicts.items() if v == "info"} == {"joint2 PDF K_I", "joint3 PDF K_I"}
    assert got["joint1 PDF K_I"] == ("288", "314.9", "±10 %", "pass")  # +9.3 %, inside the 10 % held
    assert got["joint4 PDF K_I"] == ("2400", "2522", "±10 %", "pass")
    assert got["joint2 PID K_P"] == ("19.7", "25.06", "±2 %", "FAIL")
    assert got["joint3 PID ω_n"] == ("1.833", "1.885", "±2 %", "FAIL")
    assert got["joint1 PID ω_n"] == ("0.835", "0.8356", "±2 %", "pass")
    assert "*17 reproduced within tolerance, 5 not, 2 for information*" in sec["Paper versus servosynth"]
    lin = _md_tables(sec["PID versus PDF: linear and nonlinear responses"])[0][1]
    assert lin[0] == ["joint1", "J_ef_max", "0.1789", "0.0009889", "6.95", "1.084"]
    assert "the coupled-robot simulations were skipped (`--quick`)" in text
    assert len(_figures_exist(text, tmp_path)) == 1


# ------------------------------------------------------------------------------------------ schema


def _field_names(model) -> set[str]:
    from pydantic import AliasChoices

    names = set()
    for name, f in model.model_fields.items():
        if f.alias:
            names.add(f.alias)
        elif isinstance(f.validation_alias, AliasChoices):
            names.add(f.validation_alias.choices[0])
        else:
            names.add(name)
    return names


def test_schema_names_every_method_plant_and_verification_field():
    from servosynth.methods.delayed_output_lq import DelayedOutputLQ
    from servosynth.methods.pid_pdf import PidPdf
    from servosynth.methods.robust_deterministic import RobustDeterministic
    from servosynth.plant_specs import (
        KangPlantSpec,
        KimPlantSpec,
        LinearPlantSpec,
        NikolicPlantSpec,
        model_name,
    )
    from servosynth.spec_base import Requirements, VerificationSpec

    res = run_cli("schema")
    assert res.returncode == 0, res.stderr
    sch = json.loads(res.stdout)
    defs = sch["$defs"]

    def refs(prop):
        return {r["$ref"].split("/")[-1] for r in prop.get("oneOf", prop.get("anyOf", [])) if "$ref" in r}

    methods = (DelayedOutputLQ, RobustDeterministic, PidPdf)
    assert refs(sch["properties"]["method"]) == {m.Spec.__name__ for m in methods}
    assert refs(sch["properties"]["paper"]) == {m.Paper.__name__ for m in methods}
    for m in methods:
        for model in (m.Spec, m.Paper):
            assert set(defs[model.__name__]["properties"]) == _field_names(model), model.__name__
        assert defs[m.Spec.__name__]["properties"]["kind"]["const"] == m.kind
    plants = (KimPlantSpec, LinearPlantSpec, KangPlantSpec, NikolicPlantSpec)
    assert refs(sch["properties"]["plant"]) == {p.__name__ for p in plants}
    for p in plants:
        assert set(defs[p.__name__]["properties"]) == _field_names(p), p.__name__
        assert defs[p.__name__]["properties"]["model"]["const"] == model_name(p)
    assert sch["properties"]["verification"]["$ref"] == "#/$defs/VerificationSpec"
    v = defs["VerificationSpec"]["properties"]
    assert set(v) == _field_names(VerificationSpec)
    assert v["t_final"]["default"] == 60.0 and v["t_final"]["exclusiveMinimum"] == 0
    assert v["step"]["default"] == 0.2 and v["tail_fraction"]["maximum"] == 1
    assert set(defs["Requirements"]["properties"]) == _field_names(Requirements)
    # a method-specific detail survives: Kim's Q and the bound on the spectral radius
    lq = defs["DelayedOutputLQSpec"]["properties"]
    assert lq["h"]["default"] == 2 and lq["max_spectral_radius"]["anyOf"][0]["exclusiveMaximum"] == 1


@pytest.mark.slow
def test_verify_of_a_diverging_loop_fails_every_step_requirement_quietly(tmp_path):
    """Gains that make the loop unstable: overshoot and settling fail (null in the JSON), the
    simulation says it diverged, and no numpy overflow warning reaches the user."""
    synth = run_cli("synth", EXAMPLES / "dc_motor_servo.yaml", "--out", tmp_path / "g.json")
    assert synth.returncode == 0, synth.stderr
    g = {k: 50 * v for k, v in json.loads((tmp_path / "g.json").read_text())["gains"].items()}
    out = tmp_path / "v.json"
    res = run_cli(
        "verify",
        EXAMPLES / "dc_motor_servo.yaml",
        "--gains",
        _gains_file(tmp_path / "w.json", g),
        "--out",
        out,
    )
    assert res.returncode == 1 and "Warning" not in res.stderr, res.stderr
    v = json.loads(out.read_text())
    assert v["simulation"]["diverged"] is True
    for k in ("overshoot", "settling_time", "stable"):
        assert v["requirements"][k]["pass"] is False
    assert v["requirements"]["overshoot"]["value"] is None  # unbounded
    assert "simulated loop: diverged" in res.stdout


@pytest.mark.slow
def test_gains_written_for_another_spec_are_used_with_a_warning(tmp_path):
    g = tmp_path / "g.json"
    assert run_cli("synth", KIM, "--out", g).returncode == 1  # eq (8)'s minimum overshoots the 20 %
    same = run_cli("verify", KIM, "--gains", g)
    assert "warning" not in same.stderr
    other = run_cli("verify", EXAMPLES / "kim_robust.yaml", "--gains", g)
    assert other.returncode in (0, 1)
    assert f"warning: {g} was written by synth for {KIM}" in other.stderr


@pytest.mark.slow
def test_sweep_varies_the_sample_time(tmp_path):
    g = tmp_path / "g.json"
    run_cli("synth", KIM, "--out", g)
    out = tmp_path / "s.parquet"
    vary = ("--vary", "sample_time=0.02:0.06:3")
    res = run_cli("sweep", KIM, "--gains", g, *vary, "--out", out, "--workers", "1")
    assert res.returncode == 0, res.stderr
    import pandas as pd

    assert sorted(pd.read_parquet(out)["sample_time"]) == pytest.approx([0.02, 0.04, 0.06])


@pytest.mark.slow
def test_verify_says_when_a_predicted_cycle_is_too_slow_for_the_simulated_tail(tmp_path):
    """The DC motor's describing function predicts a stable 90 s cycle; a 3 s run cannot show it,
    and verify says so (with the run length that would) instead of a bare 'none'."""
    g = tmp_path / "g.json"
    assert run_cli("synth", EXAMPLES / "dc_motor_servo.yaml", "--out", g).returncode == 0
    out = tmp_path / "v.json"
    res = run_cli("verify", EXAMPLES / "dc_motor_servo.yaml", "--gains", g, "--out", out)
    lc = json.loads(out.read_text())["limit_cycle"]
    (p,) = [p for p in lc["predicted"] if p["stable"]]
    period = 2 * math.pi / p["omega"]
    assert 60 < period < 120  # s
    assert lc["simulated"]["present"] is False
    want = f"raise verification.t_final to {2 * period / 0.3:.3g} s"
    assert want in lc["agreement"] and want in res.stdout
