"""Verdicts through the command line: the exit code, the verdict and the value of the failing requirement.

Each bundled example runs ``synth`` and ``verify`` as a user runs them (``python -m servosynth``, files
on disk). Values are pinned at the tolerance the numerics set (stated beside each); where a paper
prints the same quantity it is compared separately, at the paper's precision.

Where the tolerances come from:
- Kim: the linear figures are exact powers of a fixed matrix (rel 1e-9); the nonlinear loop is the exact
  (matrix-exponential, event-located) simulator, pinned at 1e-6 as in test_sweep; our gains come from
  IPOPT at |grad L| ~ 1e-12, so figures of our gains get 1e-5.
- Kang and Nikolić: CVODES / Radau at rtol 1e-6 agree with rtol 1e-10 reference runs of the same loops
  to 1e-7 relative (max errors, overshoots, torques; measured when these pins were set), so 1e-5.
"""

from __future__ import annotations

import json
import re

import pytest

from tests.support import EXAMPLES, example_data, run_cli


def _last_line(res) -> str:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert lines and "Traceback" not in res.stderr, res.stderr
    return lines[-1]


def _gains_file(path, gains: dict):
    path.write_text(json.dumps({"gains": gains}))
    return path


# -------------------------------------------------------------------------------------------- Kim

KIM = EXAMPLES / "kim_flexible_joint.yaml"


@pytest.fixture
def kim_synth(cli_design):
    """``synth`` of the unmodified example (4 IPOPT starts): (process, JSON, its path)."""
    _, res, out = cli_design("kim_flexible_joint")
    return res, json.loads(out.read_text()), out


def test_kim_synth_fails_on_overshoot_and_still_writes_the_design(kim_synth):
    res, g, _ = kim_synth
    assert res.returncode == 1, res.stderr
    # one line naming the failed requirement, and only that one
    assert _last_line(res) == (
        "servosynth: requirement_failed: requirement failed on the linear sampled loop: overshoot"
    )
    assert g["outcome"] == "requirement_failed" and g["success"] and g["status"] == "Solve_Succeeded"
    os_, ts = g["requirements"]["overshoot"], g["requirements"]["settling_time"]
    assert os_["pass"] is False and os_["limit"] == 0.2
    assert os_["value"] == pytest.approx(0.238455, rel=1e-5)  # linear loop of our optimum
    assert ts["pass"] is True and ts["value"] == pytest.approx(2.954574, rel=1e-5)
    assert g["failure"] == "requirement failed on the linear sampled loop: overshoot"
    assert g["cost"] == pytest.approx(199.3791088, rel=1e-7)
    # the stdout table carries the same verdict
    assert re.search(r"overshoot\s+0\.238455\s+0\.281411\s+limit 0\.2: FAIL", res.stdout), res.stdout


def test_kim_verify_eq11_fails_overshoot_and_settling(tmp_path):
    gains = _gains_file(tmp_path / "eq11.json", example_data("kim_flexible_joint")["paper"]["gains"])
    out = tmp_path / "v.json"
    res = run_cli("verify", KIM, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert _last_line(res) == "servosynth: requirement failed: settling_time, overshoot"
    v = json.loads(out.read_text())
    assert v["passed"] is False and v["outcome"] == "requirement_failed"
    r = v["requirements"]
    assert r["overshoot"] == {"value": pytest.approx(0.3357082, rel=1e-6), "limit": 0.2, "pass": False}
    # the friction hunt (0.0191 V half peak-to-peak) never enters the 2 % band (0.004 V): no settling time
    assert r["settling_time"] == {"value": None, "limit": 5.0, "pass": False}
    assert r["stable"]["pass"] is True and r["stable"]["value"] == pytest.approx(0.9446665, rel=1e-6)
    sim = v["limit_cycle"]["simulated"]
    assert sim["present"] is True
    assert sim["amplitude"] == pytest.approx(0.01911467, rel=1e-6)
    assert sim["omega"] == pytest.approx(1.102248, rel=1e-5)
    motor = next(p for p in v["limit_cycle"]["predicted"] if p["element"] == "motor")
    assert motor["M1"] == pytest.approx(0.03920708, rel=1e-6) and motor["stable"] is True
    assert re.search(r"^  overshoot\s+0\.3357\s+0\.2\s+FAIL$", res.stdout, re.M), res.stdout
    assert res.stdout.rstrip().endswith("verdict: requirements fail")


def test_kim_verify_checks_every_requirement_it_is_given(spec_file, tmp_path):
    """The limits a spec may add (limit-cycle amplitude, steady-state error, peak effort), each against
    the value verify measures on eq (11): the 0.0191 V hunt, the 0.49 mV step residue, 0.501 V."""
    data = example_data("kim_flexible_joint")
    data["requirements"].update(limit_cycle_amplitude=0.01, steady_state_error=1e-3, peak_effort=0.4)
    spec = spec_file(data)
    gains = _gains_file(tmp_path / "eq11.json", data["paper"]["gains"])
    out = tmp_path / "v.json"
    res = run_cli("verify", spec, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert _last_line(res) == (
        "servosynth: requirement failed: settling_time, overshoot, limit_cycle_amplitude, peak_effort"
    )
    r = json.loads(out.read_text())["requirements"]
    assert r["limit_cycle_amplitude"] == {
        "value": pytest.approx(0.01911467, rel=1e-6),
        "limit": 0.01,
        "pass": False,
    }
    assert r["peak_effort"] == {"value": pytest.approx(0.5011433, rel=1e-6), "limit": 0.4, "pass": False}
    # the step's residue in the tail (the ramp's is 1e-16: two integrators)
    assert r["steady_state_error"] == {
        "value": pytest.approx(4.859436e-4, rel=1e-5),
        "limit": 1e-3,
        "pass": True,
    }


def test_kim_verify_our_gains_fails_too(kim_synth, tmp_path):
    _, _, gains = kim_synth
    out = tmp_path / "v.json"
    res = run_cli("verify", KIM, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert _last_line(res) == "servosynth: requirement failed: settling_time, overshoot"
    v = json.loads(out.read_text())
    r = v["requirements"]
    assert v["passed"] is False
    # sticking friction adds overshoot to the linear loop's 23.8 %
    assert r["overshoot"] == {"value": pytest.approx(0.2800432, rel=1e-5), "limit": 0.2, "pass": False}
    assert r["settling_time"] == {"value": None, "limit": 5.0, "pass": False}
    assert r["stable"]["pass"] is True and r["stable"]["value"] == pytest.approx(0.9308370, rel=1e-6)
    sim = v["limit_cycle"]["simulated"]
    assert sim["present"] and sim["amplitude"] == pytest.approx(0.01412277, rel=1e-5)
    assert sim["omega"] == pytest.approx(1.171051, rel=1e-4)
    assert v["steady_state_error"]["ramp"] == pytest.approx(0.0, abs=1e-12)  # two integrators


# ------------------------------------------------------------------------------------------- Kang


@pytest.fixture
def kang(cli_design):
    return cli_design("kang_scara")


@pytest.mark.slow
def test_kang_synth_design_figures(kang):
    """The paper's discrete design at its own T = 8 ms with the 3.8 ms delay: every assumption holds,
    but the sampled loop linearised about z = 0 is unstable (1.105; 1.0025 without the ρ term), so the
    design fails at that T: exit 1 naming ``stable`` (verify agrees: the loaded task keeps oscillating)."""
    _, res, out = kang
    assert res.returncode == 1, res.stderr
    assert _last_line(res) == (
        "servosynth: requirement_failed: stable: the sampled loop (law linearised at z=0) is unstable: "
        "spectral radius 1.1051 at T = 0.008 s with a 0.0038 s delay, worst frozen configuration"
    )
    assert "FAIL sampled loop stable (law linearised at z=0)" in res.stdout
    assert "unmet (sufficient only) (3.12) rho bound" in res.stdout
    g = json.loads(out.read_text())
    assert g["outcome"] == "requirement_failed" and g["status"] == "design complete"
    assert g["requirements"]["stable"] == {
        "value": g["spectral_radius"],
        "limit": 1.0,
        "pass": False,
        "note": "spectral radius of the " + g["spectral_radius_meaning"],
    }
    # Γ* = (γ0/(1 − β), ∞): eigenvalues of 2x2 inverse inertias over a fixed grid (rel 1e-7)
    assert g["Gamma_star"] == [[pytest.approx(4.971143, rel=1e-7), None]]
    assert g["beta"] == pytest.approx(0.9738491, rel=1e-7)
    # the sampled linear loop with the 3.8 ms delay is over the edge (the notes' 1.0025 and 1.105)
    assert g["digital"]["linear_part_delay"] == pytest.approx(1.00250, rel=1e-4)
    assert g["digital"]["linearised_delay"] == pytest.approx(1.10510, rel=1e-4)
    assert g["spectral_radius"] == g["digital"]["linearised_delay"]
    # the paper's ρ = 50 exceeds the (3.12) bound; reported as a condition, not an assumption
    cond = g["conditions"]["(3.12) rho bound"]
    assert cond["holds"] is False and cond["margin"] == pytest.approx(0.16 - 50, abs=0.01)
    assert g["mu_star"]["simulation"] is None and g["mu_star_simulation_runs"] == []


@pytest.mark.slow
def test_kang_verify_loaded_task_keeps_oscillating(kang, tmp_path):
    spec, _, gains = kang
    out = tmp_path / "v.json"
    res = run_cli("verify", spec, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert _last_line(res) == "servosynth: requirement failed: payload"
    v = json.loads(out.read_text())
    assert v["passed"] is False and v["outcome"] == "requirement_failed"
    assert {k: r["pass"] for k, r in v["requirements"].items()} == {"no_payload": True, "payload": False}
    runs = v["runs"]
    empty, loaded = runs["no_payload"], runs["payload"]
    assert empty["stable"] is True and empty["reason"].startswith("at rest in the final dwell")
    assert empty["max_abs_error_rad"] == pytest.approx([0.04482888, 0.1043115], rel=1e-5)
    assert empty["max_abs_torque_Nm"] == pytest.approx([57.17458, 21.38479], rel=1e-5)
    assert loaded["stable"] is False
    rms = float(
        re.fullmatch(
            r"sustained oscillation in the final dwell: rms joint velocity (\S+) rad/s", loaded["reason"]
        ).group(1)
    )
    assert rms == pytest.approx(0.235, abs=5e-4) and rms > 0.05  # the criterion's v_osc
    assert loaded["max_abs_error_rad"] == pytest.approx([0.06184557, 0.2314245], rel=1e-5)
    assert loaded["max_abs_torque_Nm"] == pytest.approx([87.22256, 22.63734], rel=1e-5)
    assert "payload     UNSTABLE  max |e| = [0.0618, 0.231] rad" in res.stdout


@pytest.mark.slow
def test_kang_against_the_paper(kang):
    """The paper: Γ* = (5.2, ∞) and stable for payloads 0 ... 6.8 kg. Ours: Γ* 4.4 % lower; the
    loaded digital task (8 ms, 3.8 ms delay, surrogate parasitics) oscillates."""
    _, _, out = kang
    g = json.loads(out.read_text())
    paper = example_data("kang_scara")["paper"]
    from tests.support import rounds_to

    lo, printed = g["Gamma_star"][0][0], paper["Gamma_star_lower"]
    assert not rounds_to(lo, printed)  # 4.971 is not the printed 5.2 ...
    # ... and 4.4 % below it, inside the 10 % the report allows (RobustDeterministicPaper's default)
    assert abs(lo / printed - 1) == pytest.approx(0.04401, abs=1e-5) and abs(lo / printed - 1) <= 0.10
    assert g["mu"] == pytest.approx(paper["mu"], rel=1e-12)  # the surrogate is built to match it


# ---------------------------------------------------------------------------------------- Nikolić


@pytest.fixture
def nikolic(cli_design):
    return cli_design("nikolic_rzryry")


@pytest.mark.slow
def test_nikolic_synth_passes_on_the_single_joint_loops(nikolic):
    _, res, out = nikolic
    assert res.returncode == 0, res.stderr
    g = json.loads(out.read_text())
    r = g["requirements"]["overshoot"]
    # K_I is bisected to the 0.1 % overshoot limit: joint 2 lands just under it (bisection tolerance)
    assert r["pass"] is True and r["limit"] == 0.001
    assert r["value"] == pytest.approx(0.0009973, rel=1e-3) and r["value"] <= 0.001
    pdf_K_I = [g["gains"][f"joint{i}.pdf.K_I"] for i in range(1, 5)]
    # single-joint K_I (the bisection stops at 1e-4 relative): 314.9, 252.3, 710.4, 2522
    assert pdf_K_I == pytest.approx([314.9, 252.3, 710.4, 2522.0], rel=1e-3)


@pytest.mark.slow
def test_nikolic_verify_pdf_overshoots_on_the_coupled_robot(nikolic, tmp_path):
    spec, _, gains = nikolic
    out = tmp_path / "v.json"
    res = run_cli("verify", spec, "--gains", gains, "--out", out)
    assert res.returncode == 1, res.stderr
    assert _last_line(res) == "servosynth: requirement failed: pdf_aperiodic_forward, overshoot"
    v = json.loads(out.read_text())
    r = v["requirements"]
    assert v["passed"] is False
    assert r["pdf_aperiodic_forward"]["pass"] is False and r["pid_overshoots_forward"]["pass"] is True
    # the worst PDF joint of the forward step is joint 3, at 9.77 % against 0.1 %
    assert r["overshoot"] == {
        "value": pytest.approx(0.09773719, rel=1e-5),
        "limit": 0.001,
        "pass": False,
        "note": "PDF, coupled forward step",
    }
    fw, rv = v["runs"]["forward"], v["runs"]["reverse"]
    assert fw["pid"]["overshoot"] == pytest.approx([0.1682904, 0.7231844, 0.4121959], rel=1e-5)
    assert fw["pdf"]["overshoot"] == pytest.approx([0.005328758, 0.08997392, 0.09773719], rel=1e-5)
    assert fw["pdf"]["settling_time_s"] == pytest.approx([1.08, 1.86, 0.83], abs=1e-9)  # 10 ms grid
    # reverse: joint 2 under PDF runs away against gravity (saturated, never settles)
    assert rv["pdf"]["overshoot"][1] == pytest.approx(4.433599, rel=1e-5)
    assert rv["pdf"]["settling_time_s"][1] is None and rv["pdf"]["saturated"][1] is True
    assert v["claims"]["pdf_faster_forward"] is True and v["claims"]["pdf_faster_reverse"] is False
    s = v["gripper_sinusoid"]
    assert s["max_abs_error_rad"][3] == pytest.approx(0.1084492, rel=1e-5)
    assert s["rms_error_joint4_rad"] == pytest.approx(0.07671845, rel=1e-5)
