"""Mutation check of the core numerics: deliberate faults the test suite must catch.

Each mutant is one textual change to a formula (a sign, an index, a factor) in a fresh copy of the
checkout; the tests that cover that module run there (``pytest -x``) and must fail. Nothing in this
checkout is modified. A mutant counts as killed only when a test *fails*; a collection error or a
crash is reported separately (it would mean the mutant was not a valid program).

    python -m tests.mutation.mutation_check              # all mutants, 2 at a time
    python -m tests.mutation.mutation_check --group core # the numerics' formulas (about 3 minutes)
    python -m tests.mutation.mutation_check --group app  # verdicts, commands, factors, files
    python -m tests.mutation.mutation_check --list
    python -m tests.mutation.mutation_check --only coulomb_df_sign --jobs 1

Exit status 0 when every mutant is killed, 1 otherwise. Not collected by ``pytest`` (too slow for
the normal run); it starts with an unmutated run of the same tests, which must pass.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IGNORE = shutil.ignore_patterns(
    ".git", ".venv", "__pycache__", ".pytest_cache", "test-artifacts", "*.egg-info", "*.parquet"
)

SIM = ["tests/verification/test_simulate.py", "tests/verification/test_simulate_batch.py"]
DF = ["tests/synthesis/test_describing_function.py"]
KIM_DESIGN = [
    "tests/examples/test_notes.py::test_kim_cost_and_linear_loop_of_eq11",
    "tests/examples/test_notes.py::test_kim_model_and_eq5",
    "tests/verification/test_tuning.py::test_step_metrics_match_python_control_step_info",
]
NIK = ["tests/synthesis/test_nikolic_design.py"]
KANG = ["tests/synthesis/test_kang_design.py"]
CHECKS = ["tests/verification/test_checks.py", "tests/verification/test_simulate.py"]


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str
    group: str = "core"


# fmt: off
MUTANTS = [
    # -- tie-breaks, bounds and orderings
    Mutant("coulomb_df_sign", "synthesis/describing_function/elements.py",
           "    b = (sa + sb) ** 2 / np.pi", "    b = -(sa + sb) ** 2 / np.pi", DF,
           "sign flip of the stick-slip branch's quadrature part b of the Coulomb DF (eq 16)"),
    Mutant("delay_line_off_by_one", "synthesis/delayed_output.py",
           "u += k[i] * st[m + i * s.h - 1]", "u += k[i] * st[m + i * s.h - 2]", SIM,
           "controller feeds back y(k - ih + 1) instead of y(k - ih)"),
    Mutant("zoh_wrong_column", "plants/linear.py",
           "return E[:n, :n], E[:n, n:]", "return E[:n, :n], E[:n, n - 1 : n - 1 + m]",
           ["tests/plants/test_plants_kim.py", *SIM], "Γ of the ZOH taken from the last column of e^{AT}"),
    Mutant("integrator_without_T", "synthesis/delayed_output.py",
           "nxt.append(st[m - 1] + T * (y - r))", "nxt.append(st[m - 1] + (y - r))", SIM,
           "error integrator update x6(k+1) = x6(k) + (y - r), without the sample time"),
    # -- the same two faults in the design model (augmented loop of eq (6)-(7))
    Mutant("design_delay_off_by_one", "synthesis/delayed_output.py",
           "S[i, n + m + d - 1] = 1.0", "S[i, n + m + d - 2] = 1.0", KIM_DESIGN,
           "augmented design loop selects y(k - d + 1) for the delayed gains"),
    Mutant("design_integrator_without_T", "synthesis/delayed_output.py",
           "A0[n + m - 1, :n] = T * C", "A0[n + m - 1, :n] = C", KIM_DESIGN,
           "augmented design loop integrates the error without T"),
    # -- describing function
    Mutant("coulomb_df_small_lambda_misprint", "synthesis/describing_function/elements.py",
           "a = 1.0 - 2.0 * lam**2", "a = 1.0 - lam**2", DF,
           "the paper's printed continuous-sliding branch a = 1 - λ² (papers' README: 1 - 2λ²)"),
    Mutant("loeb_criterion_reversed", "synthesis/describing_function/limit_cycles.py",
           "stable=bool(ds_dM.real < 0)", "stable=bool(ds_dM.real > 0)", DF,
           "Loeb's stability test of a predicted limit cycle reversed"),
    # -- sampled/: stick-slip logic and the sample loop
    Mutant("stick_test_twice_the_level", "verification/sampled/events.py",
           "np.maximum(np.abs(lam) - levels, 0.0)", "np.maximum(np.abs(lam) - 2 * levels, 0.0)", SIM,
           "a stuck element holds up to twice its friction level (consistency test)"),
    Mutant("breakaway_at_half_the_level", "verification/sampled/hybrid.py",
           "r[self.i1] += self.levels[i]", "r[self.i1] += 0.5 * self.levels[i]", SIM,
           "breakaway event fires at half the friction level"),
    Mutant("sliding_friction_pushes", "verification/sampled/hybrid.py",
           "F[:, self.i1] -= s * self.levels[i] * self.cols[i]",
           "F[:, self.i1] += s * self.levels[i] * self.cols[i]", SIM,
           "sliding Coulomb torque acts along the velocity instead of against it"),
    Mutant("stuck_velocity_not_projected", "verification/sampled/hybrid.py",
           "            F[self.vidx[list(stuck)], :] = 0.0\n", "", SIM,
           "the stuck velocity's derivative is not projected to zero"),
    Mutant("computational_delay_swapped", "verification/sampled/simulate.py",
           "z[hyb.iu] = u_prev if (off == 0.0 and d_cmp > 0) else u",
           "z[hyb.iu] = u if (off == 0.0 and d_cmp > 0) else u_prev", SIM,
           "the new command is applied before the computational delay, the old one after it"),
    # -- checks.py
    Mutant("limit_cycle_peak_to_peak", "verification/checks.py",
           "amp = 0.5 * float(d.max() - d.min())", "amp = float(d.max() - d.min())", CHECKS,
           "limit-cycle amplitude reported as peak-to-peak instead of half of it"),
    Mutant("decaying_tail_is_a_cycle", "verification/checks.py",
           "tc.size >= 3 and decay >= 0.5)", "tc.size >= 3 and decay >= 0.0)", CHECKS,
           "a decaying oscillation counted as a limit cycle"),
    Mutant("settling_band_side", "verification/checks.py",
           "lvl = 1.0 + band if e[i] > 1.0 else 1.0 - band",
           "lvl = 1.0 - band if e[i] > 1.0 else 1.0 + band", CHECKS,
           "settling time interpolated to the wrong edge of the band"),
    # -- pid_pdf.py
    Mutant("pid_K_I_missing_omega", "synthesis/pid_pdf.py",
           "K_I = J * p3 * omega_n**2 / s", "K_I = J * p3 * omega_n / s", NIK,
           "eq (19) with ω_n instead of ω_n²"),
    Mutant("pdf_K_D2_damping_halved", "synthesis/pid_pdf.py",
           "2 * zeta_i * np.sqrt(m.K_i * K_D1", "zeta_i * np.sqrt(m.K_i * K_D1", NIK,
           "eq (28) without the factor 2 on ζ_i"),
    Mutant("pdf_K_I_ignores_saturation", "synthesis/pid_pdf.py",
           "lo, hi = (mid, hi) if ok_os and ok_sat else (lo, mid)",
           "lo, hi = (mid, hi) if ok_os else (lo, mid)", NIK, "the K_I bisection forgets the torque limit"),
    # -- robust_deterministic/
    Mutant("gamma1_with_plus_beta", "synthesis/robust_deterministic/design_procedure.py",
           "G1 = (gamma0 / (1.0 - ib.beta), np.inf)", "G1 = (gamma0 / (1.0 + ib.beta), np.inf)", KANG,
           "Γ1 = γ0/(1 + β) instead of γ0/(1 − β)"),
    Mutant("riccati_weight", "synthesis/robust_deterministic/loop.py",
           "np.eye(m) / (2.0 * gamma0)", "np.eye(m) / gamma0", KANG,
           "eq (3.7) with γ0 instead of 2γ0 on K B̄ B̄ᵀ K"),
    Mutant("digital_delay_not_propagated", "synthesis/robust_deterministic/loop.py",
           "Ga = Phi1 @ Gd", "Ga = Gd", KANG,
           "the held command's effect over the delay is not propagated to the end of the sample"),
]

# -- app layer: verdicts, commands, factors and files through the command line
V = "tests/app/test_verdicts.py::"
C = "tests/app/test_commands.py::"
S = "tests/app/test_sweep_cli.py::"
KIM_VERDICTS = [V + "test_kim_synth_fails_on_overshoot_and_still_writes_the_design",
                V + "test_kim_verify_eq11_fails_overshoot_and_settling",
                V + "test_kim_verify_our_gains_fails_too"]
IO = ["tests/app/test_io.py"]
APP = [
    Mutant("verify_overshoot_on_the_ramp", "servosynth/methods/delayed_output_lq/verify.py",
           '"metrics": checks.step_metrics(step.t, step.y, v.step),',
           '"metrics": checks.step_metrics(ramp.t, ramp.y, v.step),', KIM_VERDICTS,
           "verify reads the step metrics off the ramp run"),
    Mutant("failed_requirement_exit_0", "servosynth/results.py",
           "return 0 if self is Outcome.OK else 1",
           "return 0 if self in (Outcome.OK, Outcome.REQUIREMENT_FAILED) else 1", KIM_VERDICTS,
           "a failed requirement exits 0"),
    Mutant("requirement_verdict_reversed", "servosynth/results.py",
           "bool(math.isfinite(value) and value <= limit)", "bool(math.isfinite(value) and value >= limit)",
           KIM_VERDICTS, "an upper-limit requirement passes when it is exceeded"),
    Mutant("stderr_names_the_passing_requirements", "servosynth/cli.py",
           "failing = [k for k, r in result.requirements.items() if not r.passed]",
           "failing = [k for k, r in result.requirements.items() if r.passed]", KIM_VERDICTS,
           "verify's one-line failure names the requirements that hold"),
    Mutant("verify_limit_cycle_amplitude_not_reported", "servosynth/methods/delayed_output_lq/verify.py",
           '"limit_cycle_amplitude": lc.amplitude if lc.present else 0.0,',
           '"limit_cycle_amplitude": 0.0,', [V + "test_kim_verify_checks_every_requirement_it_is_given"],
           "no limit-cycle amplitude in verify's measured values (a spec limit on it would always pass)"),
    Mutant("scale_factor_applied_twice", "servosynth/plant_specs/base.py",
           "now[n] * value for n in params", "now[n] * value * value for n in params",
           [S + "test_friction_scale_grid_pinned"], "friction_scale multiplies the levels by its square"),
    Mutant("kang_payload_doubled", "servosynth/plant_specs/kang_scara.py",
           'opts["payload"] = v', 'opts["payload"] = 2 * v',
           [S + "test_kang_payload_point_is_the_loaded_verify_run"],
           "Kang's payload factor carries twice the mass"),
    Mutant("kang_mu_scale_ignored", "servosynth/plant_specs/kang_scara.py",
           'opts["mu_scale"] = v', 'opts["mu_scale"] = 1.0', [S + "test_kang_mu_scale_points"],
           "Kang's mu_scale factor changes nothing"),
    Mutant("nikolic_payload_doubled", "servosynth/plant_specs/nikolic_rzryry.py",
           '["m_t"] = v', '["m_t"] = 2 * v', [S + "test_nikolic_payload_point"],
           "Nikolic's payload factor sets twice the tool mass"),
    Mutant("sweep_seed_ignored", "servosynth/sweep.py", "args.samples, args.seed)", "args.samples, 0)",
           [S + "test_samples_are_reproducible_for_one_seed_and_differ_for_another"],
           "sweep --samples draws the same points whatever --seed says"),
    Mutant("tune_overshoot_limit_doubled", "servosynth/methods/delayed_output_lq/tune.py",
           "overshoot_max=r.overshoot if r.overshoot is not None else 0.2,",
           "overshoot_max=2 * r.overshoot if r.overshoot is not None else 0.2,",
           [C + "test_tune_limit_cycle_readjusts_eq11"],
           "tune-limit-cycle relaxes the overshoot limit to 40 %"),
    Mutant("paper_tolerance_doubled", "servosynth/blocks.py",
           "ok = abs(ours - paper) <= tol * abs(paper)", "ok = abs(ours - paper) <= 2 * tol * abs(paper)",
           [C + "test_nikolic_report"], "the report's paper rows pass at twice the stated tolerance"),
    Mutant("sweep_summary_min_overshoot", "servosynth/report.py",
           'frame["overshoot"].max(),', 'frame["overshoot"].min(),', [C + "test_report_md_with_a_sweep_file"],
           "the robustness summary shows the smallest overshoot as the largest"),
    Mutant("kang_mu_star_extra_step", "servosynth/methods/robust_deterministic/method.py",
           "sim = mu_star_simulation(robot, d, task, ms.lo, ms.hi, ms.steps)",
           "sim = mu_star_simulation(robot, d, task, ms.lo, ms.hi, ms.steps + 1)",
           [C + "test_kang_synth_brackets_mu_star_by_simulation"],
           "synth bisects one step more than the spec says"),
    Mutant("kang_verify_half_payload", "servosynth/methods/robust_deterministic/method.py",
           '("payload", spec.plant.payload_range[1])', '("payload", 0.5 * spec.plant.payload_range[1])',
           [V + "test_kang_verify_loaded_task_keeps_oscillating"], "verify carries half the spec's payload"),
    Mutant("nikolic_overshoot_from_reverse", "servosynth/methods/pid_pdf/method.py",
           'v = float(max(res["runs"]["forward"]["pdf"]["overshoot"]))',
           'v = float(max(res["runs"]["reverse"]["pdf"]["overshoot"]))',
           [V + "test_nikolic_verify_pdf_overshoots_on_the_coupled_robot"],
           "the overshoot requirement read off the reverse step"),
    Mutant("nikolic_claim_reversed", "servosynth/methods/pid_pdf/method.py",
           'bool(res["claims"]["pdf_aperiodic_forward"])', 'not res["claims"]["pdf_aperiodic_forward"]',
           [V + "test_nikolic_verify_pdf_overshoots_on_the_coupled_robot"],
           "the PDF-aperiodic claim's verdict reversed"),
    Mutant("schema_without_paper_models", "servosynth/spec.py",
           "paper_type = SkipValidation[Union[papers + (type(None),)]] if papers else Any",
           "paper_type = Any", [C + "test_schema_names_every_method_plant_and_verification_field"],
           "the JSON Schema leaves the paper section untyped"),
    Mutant("df_zero_level_not_guarded", "synthesis/describing_function/limit_cycles.py",
           "    if F <= 0.0:  # no Coulomb force", "    if F < 0.0:  # no Coulomb force",
           [C + "test_verify_and_tune_without_friction_force"],
           "the DF root solve runs on a zero friction level"),
    Mutant("write_not_atomic", "servosynth/io.py",
           "        with os.fdopen(fd, mode) as fh:", "        with open(path, mode) as fh:", IO,
           "the output written in place instead of a temp file renamed over it"),
    Mutant("temp_file_left_behind", "servosynth/io.py", "            os.unlink(tmp)", "            pass", IO,
           "a failed write leaves its temp file"),
    Mutant("hard_link_to_an_input_not_seen", "servosynth/io.py", "out.samefile(p)", "False", IO,
           "--out through a hard link overwrites the spec or the gains file"),
]
for _m in APP:
    MUTANTS.append(Mutant(*[getattr(_m, f) for f in ("name", "path", "old", "new", "tests", "what")], "app"))
# fmt: on


def _copy() -> Path:
    dst = Path(tempfile.mkdtemp(prefix="servosynth-mutant-"))
    # keep servosynth/plants -> ../plants as links: a copied folder would hold a second, unmutated module
    shutil.copytree(ROOT, dst / "repo", ignore=IGNORE, symlinks=True)
    return dst / "repo"


def _pytest(repo: Path, tests, timeout: float) -> tuple[int, str, float]:
    env = {**os.environ, "PYTHONPATH": str(repo), "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-rf", *tests]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, "timeout", time.perf_counter() - t0
    return p.returncode, p.stdout + p.stderr, time.perf_counter() - t0


def run_mutant(m: Mutant, timeout: float) -> dict:
    repo = _copy()
    try:
        f = repo / m.path
        src = f.read_text()
        if src.count(m.old) != 1:
            n = src.count(m.old)
            return {"name": m.name, "verdict": "STALE", "detail": f"pattern found {n} times in {m.path}"}
        f.write_text(src.replace(m.old, m.new))
        rc, out, sec = _pytest(repo, m.tests, timeout)
        failed = re.findall(r"^FAILED (\S+)", out, re.M)
        if rc == 1 and failed:
            verdict, detail = "killed", failed[0].split(" - ")[0]
        elif rc == 0:
            verdict, detail = "SURVIVED", "all tests passed"
        else:
            verdict, detail = "ERROR", (out.strip().splitlines() or ["?"])[-1][:200]
        return {"name": m.name, "verdict": verdict, "detail": detail, "seconds": sec}
    finally:
        shutil.rmtree(repo.parent, ignore_errors=True)


def baseline(mutants, timeout: float) -> None:
    repo = _copy()
    try:
        probe = subprocess.run(
            [sys.executable, "-c", "import servosynth.verification.sampled as s; print(s.__file__)"],
            cwd=repo,
            env={**os.environ, "PYTHONPATH": str(repo)},
            capture_output=True,
            text=True,
        )
        if not probe.stdout.strip().startswith(str(repo)):
            sys.exit(f"the copy does not import its own code: {probe.stdout or probe.stderr}")
        tests = sorted({t for m in mutants for t in m.tests})
        rc, out, sec = _pytest(repo, tests, timeout)
        if rc != 0:
            sys.exit(f"unmutated run of the selected tests failed (exit {rc}):\n{out[-3000:]}")
        print(f"baseline: {len(tests)} test selections pass unmutated ({sec:.0f} s)", flush=True)
    finally:
        shutil.rmtree(repo.parent, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="mutant names (default: all)")
    ap.add_argument(
        "--group",
        choices=("core", "app", "all"),
        default="all",
        help="core numerics, the app layer (commands, files), or both",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per pytest run")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--no-baseline", action="store_true")
    a = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if (not a.only or m.name in a.only) and a.group in ("all", m.group)]
    if a.list or not mutants:
        for m in MUTANTS:
            print(f"{m.group:<5} {m.name:<38} {m.path:<42} {m.what}")
        return 0 if a.list else 2
    if not a.no_baseline:
        baseline(mutants, a.timeout)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=a.jobs) as pool:
        results = list(pool.map(lambda m: run_mutant(m, a.timeout), mutants))
    width = max(len(m.name) for m in mutants)
    for m, r in zip(mutants, results, strict=True):
        print(f"{r['verdict']:<9} {m.name:<{width}}  {r.get('seconds', 0):5.1f} s  {r['detail']}")
    killed = sum(r["verdict"] == "killed" for r in results)
    n, sec = len(results), time.perf_counter() - t0
    print(f"kill rate: {killed}/{n} ({100 * killed / n:.0f} %) in {sec:.0f} s")
    return 0 if killed == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
