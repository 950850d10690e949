"""The numbers the example notes and the README state, recomputed, so that a note and the code cannot
drift apart silently.

Each check finds its sentence or table row in the note by a template (``{}`` a printed number that is
checked, ``{*}`` text that is not), reads the numbers and compares each with the computation at the
printed precision (support.rounds_to: the printed value must be the computed one rounded). A reworded
note fails here with "0 matches": update the template with the note. Results that unit tests pin
come from the same session fixtures (conftest.py), so nothing heavy runs twice.

Not checked here: timings and benchmark ratios; the Kim
``synth`` results (J, gains and step figures of our optima, the literal-reading study) and the
discrepancy walk-through (both being reworked); the Nikolić coupled sweeps and schedules of ``synth``/
``verify`` (292.8, 145.9, 424.6 and the tables built on them) and the investigation tables' scans; the
Kang digital chatter in simulation (0.009, 0.25 rad/s; 20 s of simulation).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from servosynth.plants import kim_flexible_joint
from servosynth.plants.kang_scara import MU_PAPER, KangScara, surrogate_parasitics
from servosynth.plants.nikolic import nikolic_robot
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure, augment
from tests.support import ROOT, example, rounds_to

_NUM = r"([+−-]?\d+(?:\.\d+)?(?:e[−-]?\d+)?)"


class Note:
    """A Markdown note with its whitespace collapsed (prose wraps anywhere)."""

    def __init__(self, path: str, text: str | None = None):
        self.path = path
        self.text = " ".join((ROOT / path).read_text().split()) if text is None else text

    def section(self, start: str, end: str | None = None) -> Note:
        i = self.text.index(start)
        j = self.text.index(end, i) if end else len(self.text)
        return Note(self.path, self.text[i:j])

    def numbers(self, template: str) -> list[str]:
        parts = re.split(r"(\{\}|\{\*\})", " ".join(template.split()))
        rx = "".join(_NUM if p == "{}" else ".{0,300}?" if p == "{*}" else re.escape(p) for p in parts)
        found = re.findall(rx, self.text)
        assert len(found) == 1, f"{self.path}: {len(found)} matches of {template!r}"
        return list(found[0]) if isinstance(found[0], tuple) else [found[0]]

    def check(self, template: str, *computed):
        """Each ``{}`` of ``template`` must print the matching computed value (None: not checked)."""
        printed = self.numbers(template)
        assert len(printed) == len(computed), (template, printed)
        bad = [
            (p, c) for p, c in zip(printed, computed, strict=True) if c is not None and not rounds_to(c, p)
        ]
        assert not bad, f"{self.path}: printed vs computed {bad} in {template!r}"


KIM = Note("examples/kim_flexible_joint.md")
KANG = Note("examples/kang_scara.md")
NIK = Note("examples/nikolic_rzryry.md")
README = Note("README.md")

# ---------------------------------------------------------------------------------------------- Kim

KIM_EX = example("kim_flexible_joint")
T = KIM_EX["sample_time"]


def _kim_controller(gains) -> DelayedOutputController:
    return DelayedOutputController.from_dict(DelayedOutputStructure(T), gains)


def _hunt(plant, gains, t_final=60.0):
    from servosynth.verification.checks import detect_limit_cycle
    from servosynth.verification.references import Step
    from servosynth.verification.sampled import simulate

    sol = simulate(plant, _kim_controller(gains), Step(0.2), t_final)
    return sol, detect_limit_cycle(sol.t, sol.y)


def test_kim_model_and_eq5():
    p = kim_flexible_joint()
    KIM.check("The motor-friction column is 1/(n·Jm) = {}", p.friction[0].column[3])
    Phi, _ = p.discretize(T)
    eq5 = np.array(KIM_EX["paper"]["eq5"]["Phi"])
    KIM.check(
        "misprinted column 4 ({}, {}, {} instead of {}, {}, {})", *Phi[[0, 2, 3], 3], *eq5[[0, 2, 3], 3]
    )
    printed = augment(eq5, KIM_EX["paper"]["eq5"]["Gamma"], p.C, DelayedOutputStructure(T))
    eq11 = [KIM_EX["paper"]["gains"][f"K{i}"] for i in range(1, 7)]
    KIM.check("the eq (11) gains are *unstable* on it (spectral radius {})", printed.spectral_radius(eq11))


def test_kim_cost_and_linear_loop_of_eq11():
    from servosynth.synthesis.lq_problem import DelayedOutputProblem
    from servosynth.verification.tuning import evaluate_gains

    p, m = kim_flexible_joint(), KIM_EX["method"]
    s = DelayedOutputStructure(T, m["h"], m["n_delays"], m["integrators"])
    eq11 = [KIM_EX["paper"]["gains"][f"K{i}"] for i in range(1, 7)]
    J = {
        ic: DelayedOutputProblem(p, s, np.diag(m["Q"]), m["R"], initial_condition=ic).cost(eq11)
        for ic in ("relaxed", "literal")
    }
    KIM.check("| relaxed (the example) | {*} | {} | Solve_Succeeded", J["relaxed"])
    KIM.check("| literal, ρ ≤ {} | {*} | {} | does not converge", np.exp(-4 * T / 5.0), J["literal"])
    KIM.check("| literal, ρ ≤ 0.99 | {*} | {} | Solved_To_Acceptable_Level", J["literal"])
    KIM.check("exp(−4T/Ts) = {} for Ts = {} s", np.exp(-4 * T / 5.0), 5.0)
    lin = evaluate_gains(p, _kim_controller(KIM_EX["paper"]["gains"]))
    KIM.check(
        "| eq (11), paper | {} % | {} s | {} |", 100 * lin.overshoot, lin.settling_time, lin.spectral_radius
    )


def test_kim_limit_cycle_table():
    from servosynth.synthesis.describing_function import LAMBDA_STAR, predict_limit_cycles

    KIM.check("λ* = 2/√(π²+4) ≈ {}", LAMBDA_STAR)
    t1 = KIM_EX["paper"]["table1"]
    rows = {
        "L1": "| L1 = eq (11) | {}, {}, {} | {}, {}, {} | {} V at {} rad/s | {} V at {} rad/s |",
        "L2": "| L2 | {}, {}, {} | {}, {}, {} | {} V at {} rad/s | {} V |",
        "L3": "| L3 = eq (18) | {}, {}, {} | {}, {}, {} | {} V at {} rad/s | none |",
    }
    hunts, preds = {}, {}
    for case, row in rows.items():
        ctrl = _kim_controller(t1[case]["gains"])
        (pred,) = predict_limit_cycles(kim_flexible_joint(), ctrl, cut="motor").stable
        preds[case] = pred
        sol, lc = _hunt(kim_flexible_joint(), t1[case]["gains"])
        hunts[case] = (sol, lc)
        df, measured = t1[case]["describing_function"], t1[case]["actual_system"]
        paper = [measured[k] for k in ("M1", "omega") if measured[k]]
        KIM.check(
            row,
            pred.omega,
            pred.M_volts,
            pred.M1,
            df["omega"],
            df["M_volts"],
            df["M1"],
            lc.amplitude,
            lc.omega,
            *paper,
        )
    sol, lc = hunts["L1"]
    stuck = sol.stuck[sol.t >= lc.tail_start, 0].mean()
    assert abs(stuck - 2 / 3) < 0.03, stuck  # "motor stuck about 2/3 of the time"
    KIM.check("so its frequency ({} rad/s) is far from the DF's {}", lc.omega, preds["L1"].omega)
    KIM.check("with the load friction as well a {} mV cycle remains", 1e3 * hunts["L3"][1].amplitude)
    KIM.check(
        "(90 s runs give {} and {} V for L2 and L3)",
        *(_hunt(kim_flexible_joint(), t1[c]["gains"], 90.0)[1].amplitude for c in ("L2", "L3")),
    )
    KIM.check("L3's M1 ({}) would print {}", preds["L3"].M1, round(preds["L3"].M1, 3))


@pytest.mark.slow
def test_kim_tune_limit_cycle():
    from servosynth.verification.tuning import evaluate_gains, readjust_gains, simulated_limit_cycle

    p, t1 = kim_flexible_joint(), KIM_EX["paper"]["table1"]
    res = readjust_gains(p, _kim_controller(KIM_EX["paper"]["gains"]))
    g = res.gains
    KIM.check(
        "takes eq (11) to K1 = {}, K5 = {}, K6 = {}: predicted M1 {} → {} V, simulated {*} {} → {} V",
        g["K1"],
        g["K5"],
        g["K6"],
        res.predicted_before,
        res.predicted_after,
        res.simulated_before.amplitude,
        res.simulated_after.amplitude,
    )
    l3 = _kim_controller(t1["L3"]["gains"])
    m3 = evaluate_gains(p, l3)
    KIM.check(
        "L3 predicts {} V and simulates {} V but breaks ρ ≤ {} ({}) and the {} s settling time ({} s)",
        m3.M1,
        simulated_limit_cycle(p, l3).amplitude,
        res.max_spectral_radius,
        m3.spectral_radius,
        res.settling_time_max,
        m3.settling_time,
    )


# --------------------------------------------------------------------------------------------- Kang

KANG_EX = example("kang_scara")
KP = KANG_EX["paper"]
REPEATED = KangScara(parasitics=surrogate_parasitics(pattern="repeated"))
TH2 = np.linspace(0.0, np.pi, 7)
PAYLOADS = [0.0, KANG_EX["plant"]["payload_range"][1]]


def _extended_arm(robot=None):
    from servosynth.synthesis.robust_deterministic import frozen_forms

    ((_, _, s),) = frozen_forms(KangScara() if robot is None else robot, [0.0], [0.0])
    return s


@pytest.mark.slow
def test_kang_results_table(kang_design, kang_linear, kang_mu_star):
    d = kang_design("discrete_design")
    b = kang_linear("butterworth")
    KANG.check("μ = {} s. Two surrogates", MU_PAPER)
    KANG.check(
        "| B_o (one scalar over θ2 ∈ [0, π], payload 0–{} kg) | {} 1/(kg·m²) | – |",
        PAYLOADS[1],
        d.inertia.B_o,
    )
    KANG.check("| β | {} | ≈ {} implied |", d.inertia.beta, 1 - KP["discrete_design"]["gamma0"] / 5.2)
    KANG.check("| Γ1 = γ0/(1−β) | ({}, ∞) | – |", d.Gamma_1[0])
    lo = d.Gamma_star[0][0]
    KANG.check(
        "| Γ* | ({}, ∞), {} % at the lower end | ({}, ∞) |",
        lo,
        100 * (lo / KP["Gamma_star_lower"] - 1),
        KP["Gamma_star_lower"],
    )
    c, dd = b["continuous_design"], b["discrete_design"]
    KANG.check(
        "| ρ bound (3.12), Lyapunov P | {} (discrete), {} (continuous) | ρ = {}, {} used |",
        dd["lyapunov"],
        c["lyapunov"],
        KP["discrete_design"]["rho"],
        KP["continuous_design"]["rho"],
    )
    KANG.check(
        "| ρ bound (3.12), best P (LMI, clarabel) | {} (discrete), {} (continuous) |", dd["lmi"], c["lmi"]
    )
    KANG.check(
        "| μ bound (Khalil Thm 11.3, common P1 LMI) | {} s discrete, {} s continuous |",
        dd["khalil"],
        c["khalil"],
    )
    KANG.check(
        "| linear μ* (ρ = 0), worst frozen θ2, payload | {} μ discrete, {} μ continuous |",
        dd["lin"],
        c["lin"],
    )
    KANG.check(
        "| linear μ*, law linearised at z = 0 (γ1 + ρ/ε) | {} μ discrete, {} μ continuous |",
        dd["rho"],
        c["rho"],
    )
    KANG.check(
        "| μ* by simulation, continuous (Fig. 5) design | stable {} μ, unstable {} μ | "
        "stable {} μ, unstable {} μ |",
        kang_mu_star.stable_at,
        kang_mu_star.unstable_at,
        KP["mu_star_stable_scale"],
        KP["mu_star_unstable_scale"],
    )
    KANG.check("| digital 8 ms, no delay, spectral radius | {} | – |", b["digital"][2])
    KANG.check("| digital 8 ms + 3.8 ms delay | {} (γ1), {} (γ1 + ρ/ε) |", b["digital"][1], b["digital"][3])
    # the paragraphs repeat them
    KANG.check(
        "stable without the delay ({}), over the edge with it ({} for the linear part, {} with ρ linearised)",
        b["digital"][2],
        b["digital"][1],
        b["digital"][3],
    )
    KANG.check("The linearisation at z = 0 for the extended arm gives {} μ", c["rho"])
    KANG.check(
        "by factors {} / {} even with the best P",
        KP["discrete_design"]["rho"] / dd["lmi"],
        KP["continuous_design"]["rho"] / c["lmi"],
    )


@pytest.mark.slow
def test_kang_surrogates_table(kang_design, kang_linear, kang_mu_star, kang_task_run):
    for name, row in (
        (
            "butterworth",
            "| butterworth (default) | {} / {} | {} / {} | ({}, {}) | {} s / {} s | "
            "{} / {}; {} / {} | {} / {} | ({}, ∞) |",
        ),
        (
            "repeated",
            "| repeated (worst case) | {} / {} | {} / {} | ({}, {}) | {} s / {} s | "
            "{} / {}; {} / {} | {} / {} | ({}, ∞) |",
        ),
    ):
        r = kang_linear(name)
        c, d = r["continuous_design"], r["discrete_design"]
        bracket = (
            (kang_mu_star.stable_at, kang_mu_star.unstable_at) if name == "butterworth" else (0.70, 0.7319)
        )
        KANG.check(
            row,
            c["lin"],
            d["lin"],
            c["rho"],
            d["rho"],
            *bracket,
            c["khalil"],
            d["khalil"],
            *r["digital"],
            c["lyapunov"],
            c["lmi"],
            kang_design("discrete_design", name).Gamma_star[0][0],
        )
    # the repeated bracket's ends are the runs of test_kang_simulation
    assert not kang_task_run(0.70, "repeated")[0] and kang_task_run(0.7319, "repeated")[0]
    KANG.check("| paper | – | – | ({}, {}) |", KP["mu_star_stable_scale"], KP["mu_star_unstable_scale"])
    rep = kang_linear("repeated")["continuous_design"]
    KANG.check(
        "(μ*/μ ≈ {}, nonlinear simulation; {} linearised; even ρ = 0 only reaches {})",
        0.7319,
        rep["rho"],
        rep["lin"],
    )
    KANG.check(
        "would be unstable without any delay (spectral radius {})", kang_linear("repeated")["digital"][0]
    )


@pytest.mark.slow
def test_kang_worst_frozen_configuration_is_the_extended_arm(kang_design):
    from servosynth.verification.kang import linear_mu_star_grid

    d = kang_design("continuous_design")
    g = linear_mu_star_grid(KangScara(), d, d.linearised_gain, TH2, PAYLOADS)
    assert g["at"] == {"theta2": 0.0, "payload": 0.0}
    KANG.check(
        "| linear μ*, law linearised at z = 0 (γ1 + ρ/ε) | {*} μ discrete, {} μ continuous |",
        g["min"] / MU_PAPER,
    )


@pytest.mark.slow
def test_kang_simulation_runs(kang_mu_star, kang_task_run):
    rms = {
        round(k, 2): float(why.split("rms joint velocity ")[1].split()[0])
        for k, bad, why, _ in kang_mu_star.runs
        if bad
    }
    at_rest = [k for k in (2.0, 4.0, 5.0) if not kang_task_run(k)[0]]
    assert at_rest == [2.0, 4.0, 5.0]
    six = kang_task_run(6.0)
    assert six[0] and six[2] is None
    KANG.check(
        "Butterworth: {}, {}, {} μ at rest; {}, {} μ rms velocity {}, {} rad/s in the final dwell; "
        "{} μ {} rad/s.",
        *at_rest,
        5.2332,
        5.4772,
        rms[5.23],
        rms[5.48],
        6.0,
        six[1].max(),
    )
    KANG.check("(5 μ stable, {} μ oscillating, {*} diverging)", 6.0)
    half, low, osc, two = (kang_task_run(k, "repeated") for k in (0.5, 0.70, 0.7319, 2.0))
    assert not half[0] and not low[0] and osc[0] and osc[2] is None and two[0] and two[1] is None
    KANG.check("Repeated: {}, {} μ at rest; {}, {*} oscillating (about {*}, {*} rad/s rms", 0.5, 0.70, 0.7319)
    # The rms of this marginal oscillation moves by about ±5 % with the integrator and its tolerance
    # (CVODES 2.66 at rtol 1e-6..1e-10, scipy BDF 2.63, Radau 2.80..2.87): held at that spread.
    printed = float(KANG.numbers("oscillating (about {}, {*} rad/s rms")[0])
    assert osc[1].max() == pytest.approx(printed, rel=0.1)
    KANG.check("{} μ diverges at {} s.", 2.0, two[2])


@pytest.mark.slow
def test_kang_digital_repeated_surrogate_diverges(kang_design, kang_task_run):
    from servosynth.verification.kang import simulate_task

    ds = KP["discrete_design"]
    t = KANG_EX["method"]["task"]
    task = dataclasses.replace(kang_task_run.task, t_pick=t["t_pick"], t_place=t["t_place"])
    d = kang_design("discrete_design", "repeated")
    when = {}
    for payload in PAYLOADS:
        for delay in (0.0, ds["computational_delay"]):
            sol = simulate_task(
                REPEATED, d, task, payload=payload, sample_time=ds["sample_time"], computational_delay=delay
            )
            assert sol.diverged
            when.setdefault(delay, set()).add(round(sol.t_diverged, 6))
    assert all(len(v) == 1 for v in when.values())  # before the pick: the payload does not matter
    KANG.check(
        "diverges for both payloads, without the delay (t = {} s) and with it ({} s)",
        *(next(iter(when[k])) for k in (0.0, ds["computational_delay"])),
    )


def test_kang_model_choices(kang_design):
    from servosynth.synthesis.robust_deterministic import design, linear_mu_star
    from servosynth.verification.kang import PickAndPlace

    c = KP["continuous_design"]
    q = c["Q"]  # the per-joint reading: (q1..q4) weigh (θ1, ω1, θ2, ω2), in our order (θ1, θ2, ω1, ω2)
    per_joint = design(
        KangScara(),
        np.diag([q[0], q[2], q[1], q[3]]),
        c["gamma0"],
        c["gamma1"],
        c["epsilon"],
        c["rho"],
        lmi=False,
    )
    s = _extended_arm()
    KANG.check(
        "gives the Fig. 5 design a linear μ* (ρ linearised) of {} μ",
        linear_mu_star(s, per_joint.Kbar, per_joint.linearised_gain) / MU_PAPER,
    )
    t = KANG_EX["method"]["task"]
    task = PickAndPlace(tuple(map(tuple, t["waypoints"])), tuple(t["durations"]))
    ds = KP["discrete_design"]
    d = design(
        KangScara(),
        ds["Q"],
        ds["gamma0"],
        ds["gamma1"],
        ds["epsilon"],
        ds["rho"],
        lmi=False,
        velocity_bound=task.peak_velocity(),
    )
    KANG.check(
        "with no viscous friction, rhs {}). With the real Coriolis slope at the task's peak speed ({} rad/s) "
        "α3 = {}, lhs {} ≫ rhs",
        d.alphas["rhs_3iv"],
        task.peak_velocity(),
        d.alphas["alpha3_exact_coriolis"],
        d.alphas["lhs_3iv_exact_coriolis"],
    )


def test_readme_mu_star_benchmark_figure(kang_design):
    from servosynth.synthesis.robust_deterministic import frozen_forms, linear_mu_star

    # benchmarks/run.py: the example's (discrete) design, one frozen configuration θ2 = π/2, no payload
    d = kang_design("discrete_design")
    ((_, _, s),) = frozen_forms(KangScara(), [np.pi / 2], [0.0])
    mu = linear_mu_star(s, d.Kbar, d.gamma1)
    README.check("μ* ours {} s (dense 406-order pencil: {} s), bisection", mu, mu)


def test_readme_limit_cycle_benchmark_figure():
    from servosynth.synthesis.describing_function import predict_limit_cycles

    ctrl = _kim_controller(KIM_EX["paper"]["gains"])
    n = len(predict_limit_cycles(kim_flexible_joint(), ctrl, cut="motor"))
    README.check(
        "limit-cycle prediction, Kim L1 (1500-point scan + root solve) | {*} | {} intersection(s)", n
    )


# ------------------------------------------------------------------------------------------ Nikolić

NIK_EX = example("nikolic_rzryry")
NP = NIK_EX["paper"]


def test_nikolic_J_ef_table(nikolic_designs):
    from servosynth.synthesis.pid_pdf import pid_pole_placement

    r = nikolic_robot()
    grid = r.workspace_grid([0.0, -np.pi, -np.pi], [0.0, np.pi, np.pi], 121)
    H = np.array([np.diag(r.link_inertia(q)) for q in grid])
    j1, ws = nikolic_designs[0].joint, H.max(axis=0)
    start, target = np.diag(r.link_inertia(np.zeros(3))), np.diag(r.link_inertia(np.ones(3)))
    w = [d.pid.omega_n for d in nikolic_designs]
    ws1 = dataclasses.replace(j1, J_ef_max=j1.motor.J_a + ws[0] / j1.N**2)
    p_ws = pid_pole_placement(ws1)
    table = NIK.section("**J_ef range.**", "With the workspace maximum")
    table.check(
        "| 1 | {} | **{}** | {} (arm horizontal, stretched) | **{}** (paper {}) | {} |",
        start[0],
        target[0],
        ws[0],
        w[0],
        NP["omega_n"][0],
        p_ws.omega_n,
    )
    table.check("| 2 | **{}** | {} | {} (θ3 = 0) | {} | {} |", start[1], target[1], ws[1], w[1], w[1])
    table.check("| 3 | {} | {} | {} | {} | {} |", start[2], target[2], ws[2], w[2], w[2])
    NIK.check(
        "With the workspace maximum for joint 1, K_I1 = {} ({} %) and K_D1 = {} ({} %), outside {} %.",
        p_ws.K_I,
        100 * (p_ws.K_I / NP["pid"]["K_I"][0] - 1),
        p_ws.K_D,
        100 * (p_ws.K_D / NP["pid"]["K_D"][0] - 1),
        100 * NP["tolerances"]["pid"],
    )


def _pct(ours, paper):
    return 100 * (ours / paper - 1)


def test_nikolic_gain_tables(nikolic_designs):
    from servosynth.synthesis.pid_pdf import pdf_max_K_I, pid_gains

    pid, pdf, w = NP["pid"], NP["pdf"], NP["omega_n"]
    d = nikolic_designs
    rows = {
        0: "| 1 | {} / {} | {} / {} ({} %) | {} / {} ({} %) | {} / {} ({} %) |",
        2: "| 3 | {} / {} | {} / {} ({} %) | {} / {} ({} %) | {} / {} ({} %) |",
    }
    for i, row in rows.items():
        g = [(getattr(d[i].pid, k), pid[k][i]) for k in ("K_P", "K_I", "K_D")]
        NIK.check(row, d[i].pid.omega_n, w[i], *(x for o, p in g for x in (o, p, _pct(o, p))))
    p1 = d[1].pid
    NIK.check(
        "| 2, at the saturation ω_n | {} / {} | {} / {} | {} / {} | {} / {} |",
        p1.omega_n,
        w[1],
        p1.K_P,
        pid["K_P"][1],
        p1.K_I,
        pid["K_I"][1],
        p1.K_D,
        pid["K_D"][1],
    )
    g = pid_gains(d[1].joint, w[1])
    NIK.check(
        "| 2, at the printed ω_n = {} | {} | {} / {} ({} %) | {} / {} ({} %) | {} / {} ({} %) |",
        w[1],
        w[1],
        *(
            x
            for o, k in zip(g, ("K_P", "K_I", "K_D"), strict=True)
            for x in (o, pid[k][1], _pct(o, pid[k][1]))
        ),
    )
    p4 = d[3].pid
    NIK.check("| 4 (not in the paper) | {} | {} | {} | {} |", p4.omega_n, p4.K_P, p4.K_I, p4.K_D)
    g3 = pid_gains(d[2].joint, w[2])
    NIK.check(
        "At the printed ω_n3 = {} the gains would be {}, {}, {} ({} %, {} %, {} %)",
        w[2],
        *g3,
        *(_pct(o, pid[k][2]) for o, k in zip(g3, ("K_P", "K_I", "K_D"), strict=True)),
    )
    NIK.check("which follow from {}.", d[2].pid.omega_n)
    limits = {0: "overshoot-bound", 1: "overshoot", 2: "overshoot", 3: "saturation"}
    for i in range(4):
        f = d[i].pdf
        NIK.check(
            f"| {i + 1} | {{}} / {{}} | {{}} / {{}} ({{}} %) | "
            f"{{}} ({limits[i]}; NLP {{*}}) | {{*}} | {{}} ({{*}}) |",
            f.K_D1,
            pdf["K_D1"][i],
            f.K_D2,
            pdf["K_D2"][i],
            _pct(f.K_D2, pdf["K_D2"][i]),
            f.K_I,
            pdf["K_I"][i],
        )
    NIK.check(
        "| 4 | {*} (saturation; NLP {*}) | (single joint) {} | {} ({} %) |",
        d[3].pdf.K_I,
        pdf["K_I"][3],
        _pct(d[3].pdf.K_I, pdf["K_I"][3]),
    )
    f1 = d[0].pdf
    NIK.check(
        "with 0 the single-joint K_I1 is {}, with 1e-6 it is {}",
        *(pdf_max_K_I(d[0].joint, f1.K_D1, f1.K_D2, 1.0, tol).K_I for tol in (0.0, 1e-6)),
    )
    NIK.check(
        "(single joint: {} % and {} %; coupled: {*})",
        _pct(f1.K_I, pdf["K_I"][0]),
        _pct(d[3].pdf.K_I, pdf["K_I"][3]),
    )
    NIK.check(
        "K_D2 of joint 2 is {} % above the printed {} (all other K_D within {} %)",
        _pct(d[1].pdf.K_D2, pdf["K_D2"][1]),
        pdf["K_D2"][1],
        max(abs(_pct(d[i].pdf.K_D2, pdf["K_D2"][i])) for i in (0, 2, 3)),
    )


@pytest.mark.slow
def test_nikolic_nlp_figures(nikolic_designs):
    from servosynth.synthesis.pid_pdf import pdf_max_K_I_nlp

    m = NIK_EX["method"]
    nlp = [
        pdf_max_K_I_nlp(d.joint, d.pdf.K_D1, d.pdf.K_D2, m["step"], m["overshoot_tol"]).K_I
        for d in nikolic_designs
    ]
    limits = ("overshoot-bound", "overshoot", "overshoot", "saturation")
    for i, d in enumerate(nikolic_designs):
        NIK.check(f"| {i + 1} | {{*}} | {{}} ({limits[i]}; NLP {{}}) |", d.pdf.K_I, nlp[i])
        assert abs(nlp[i] / d.pdf.K_I - 1) < 1e-4  # "agrees to 0.01 %"


def test_nikolic_K_D1_factor_and_kick(nikolic_designs):
    from servosynth.synthesis.pid_pdf import pdf_K_D1

    m = NIK_EX["method"]
    u9, u12 = nikolic_designs[0].joint.motor, nikolic_designs[1].joint.motor
    per_c = u12.K_i * m["theta_d_max"] / (u12.M_max * u12.R)  # K_D1 of joint 2 per unit c
    NIK.check(
        "gives {} and {} for c = {} (c from the printed {}: {} ± {})",
        pdf_K_D1(u9, m["theta_d_max"]),
        pdf_K_D1(u12, m["theta_d_max"]),
        m["K_D1_factor"],
        NP["pdf"]["K_D1"][1],
        NP["pdf"]["K_D1"][1] * per_c,
        0.05 * per_c,
    )
    c = 4 / m["zeta_i"] ** 2
    NIK.check(
        "`4/ζ_i² = {}` fits {} but gives {} for joint 2 (prints as {})",
        c,
        pdf_K_D1(u9, m["theta_d_max"], c),
        pdf_K_D1(u12, m["theta_d_max"], c),
        pdf_K_D1(u12, m["theta_d_max"], c),
    )
    NIK.check(
        "= M_max R/(K_i K_θ θ_d) = {} exactly (paper {} for both)",
        u9.M_max * u9.R / (u9.K_i * m["K_theta"] * m["step"]),
        NP["pid"]["K_P"][0],
    )


def test_nikolic_omega_n2_coincidence(nikolic_designs):
    from scipy.optimize import brentq

    from servosynth.synthesis.pid_pdf import pid_gains

    j2 = nikolic_designs[1].joint
    mo, N = j2.motor, j2.N
    G2 = abs(nikolic_robot().gravity(np.ones(3))[1])
    G2g = abs(nikolic_robot(gripper=True).gravity(np.r_[np.ones(3), 0.0])[1])
    kick = NP["pid"]["K_P"][1] * mo.K_i / mo.R

    def equal(w):
        return pid_gains(j2, w)[0] * mo.K_i / mo.R - G2 / N

    NIK.check(
        "The single-joint saturation search gives {} (P kick = {} N·m)",
        nikolic_designs[1].pid.omega_n,
        nikolic_designs[1].pid.K_P * mo.K_i / mo.R,
    )
    NIK.check(
        "the P kick, {}·K_i/R = {} N·m, equals the static gravity torque of joint 2 at the target pose, "
        "|G2(0, 1, 1)|/N = {}/{} = {} N·m (the ω_n2 for which they are equal is {})",
        NP["pid"]["K_P"][1],
        kick,
        G2,
        N,
        G2 / N,
        brentq(equal, 0.5, 1.0),
    )
    NIK.check("at the target, i.e. {} M_max", G2 / N / mo.M_max)
    NIK.check(
        "(the holding torque at the target is {} M_max with three segments and {} M_max with segment 4: "
        "|G2|/N = {} and {} N·m)",
        G2 / N / mo.M_max,
        G2g / N / mo.M_max,
        G2 / N,
        G2g / N,
    )
    NIK.check(
        "The single-joint model allows about twice the printed K_I2, K_I3 ({} vs {}, {} vs {})",
        nikolic_designs[1].pdf.K_I,
        NP["pdf"]["K_I"][1],
        nikolic_designs[2].pdf.K_I,
        NP["pdf"]["K_I"][2],
    )
    NIK.check(
        "| single joint | {} (overshoot) | {} (overshoot) | {} (overshoot) |",
        *(d.pdf.K_I for d in nikolic_designs[:3]),
    )
    NIK.check("| **paper (Table 2)** | {} | {} | {} |", *NP["pdf"]["K_I"][:3])


@pytest.mark.slow
def test_nikolic_paper_gain_step_table(nikolic_claims):
    table = NIK.section("The paper's printed gains", "With gravity feed-forward")
    runs = nikolic_claims(False)["runs"]
    for run in ("forward", "reverse"):
        for i in range(3):
            p, f = runs[run]["pid"], runs[run]["pdf"]
            ts = [p["settling_time_s"][i], f["settling_time_s"][i]]
            cells = ["{}" if np.isfinite(t) else "inf" for t in ts]
            table.check(
                f"| {run} | {i + 1} | {{}} | {cells[0]} | {{}} | {{}} | {cells[1]} | {{}} |",
                100 * p["overshoot"][i],
                *[t for t in ts[:1] if np.isfinite(t)],
                p["peak_torque_over_M_max"][i],
                100 * f["overshoot"][i],
                *[t for t in ts[1:] if np.isfinite(t)],
                f["peak_torque_over_M_max"][i],
            )


@pytest.mark.slow
def test_nikolic_feedforward_and_claims(nikolic_claims, nikolic_designs):
    from servosynth.synthesis.pid_pdf import pdf_step, pid_step

    ff = nikolic_claims(True)["runs"]
    fw, rv = ff["forward"], ff["reverse"]
    NIK.check(
        "forward: PID overshoot {}, {}, {} %; PDF {}, {}, {} % (t_s {}, {}, {} s); "
        "reverse: PDF {}, {}, {} %.",
        *(100 * v for v in fw["pid"]["overshoot"]),
        *(100 * v for v in fw["pdf"]["overshoot"]),
        *fw["pdf"]["settling_time_s"],
        *(100 * v for v in rv["pdf"]["overshoot"]),
    )
    d1 = nikolic_designs[0]
    j, p, f = d1.joint, d1.pid, d1.pdf
    NIK.check(
        "the PID step overshoots {} % at J_ef max ({} % at J_ef min for joint 1)",
        100 * pid_step(j, p.K_P, p.K_I, p.K_D).overshoot,
        100 * pid_step(j, p.K_P, p.K_I, p.K_D, J_ef=j.J_ef_min).overshoot,
    )
    paper = nikolic_claims(False)["runs"]
    NIK.check("Joint 2's {*}-{} % on the coupled robot", 100 * paper["forward"]["pid"]["overshoot"][1])
    NIK.check("Feed-forward brings it to {} %.", 100 * fw["pid"]["overshoot"][1])
    ratio = [
        a / b
        for a, b in zip(
            paper["forward"]["pid"]["settling_time_s"],
            paper["forward"]["pdf"]["settling_time_s"],
            strict=True,
        )
    ]
    NIK.check("(0 % overshoot, settling {}-{} times faster)", min(ratio), max(ratio))
    NIK.check(
        "({} % with the single-joint K_I1 = {})",
        100 * pdf_step(j, f.K_I, f.K_D1, f.K_D2, J_ef=j.J_ef_min).overshoot,
        f.K_I,
    )
    NIK.check(
        "joint 2 ({*} ours, {} % paper's gains) and joint 3 ({*} / {} %)",
        100 * paper["reverse"]["pdf"]["overshoot"][1],
        100 * paper["reverse"]["pdf"]["overshoot"][2],
    )
    NIK.check("with gravity feed-forward it is down to {} % (joint 3)", 100 * rv["pdf"]["overshoot"][2])


def test_nikolic_single_joint_schedule(nikolic_designs, nikolic_gripper_schedule):
    from servosynth.synthesis.pid_pdf import pdf_max_K_I

    def K(i, step):
        d = nikolic_designs[i]
        return pdf_max_K_I(d.joint, d.pdf.K_D1, d.pdf.K_D2, step, NIK_EX["method"]["overshoot_tol"]).K_I

    NIK.check(
        "K_I* is flat up to 1 rad ({}, {}, {}) and drops at 1.5 rad for joints 2 and 3 ({}, {})",
        *(K(i, 1.0) for i in range(3)),
        K(1, 1.5),
        K(2, 1.5),
    )
    assert [K(i, 0.25) for i in range(3)] == [K(i, 1.0) for i in range(3)]
    s = nikolic_gripper_schedule
    NIK.check(
        "K_I* = {}, {}, {}, {}, {}, {} for 0.25 ... 1.5 rad; a fixed K_I = {} (designed at 1 rad) "
        "overshoots by {} % at 1.25 rad and {} % at 1.5 rad",
        *s.K_I,
        s.fixed_K_I,
        *(100 * s.fixed_overshoot[-2:]),
    )


def test_nikolic_gripper_sinusoid(nikolic_designs, gripper_tracking_run):
    from servosynth.verification.nikolic import gripper_tracking

    m = NIK_EX["method"]
    s = m["sinusoid"]
    ours = [
        [d.pdf.K_I for d in nikolic_designs],
        [d.pdf.K_D1 for d in nikolic_designs],
        [d.pdf.K_D2 for d in nikolic_designs],
    ]
    g = gripper_tracking(
        nikolic_robot(gripper=True), ours, np.zeros(4), s["amplitude"], s["omega"], s["t_final"], m["K_theta"]
    )
    j = nikolic_designs[3].joint

    def T(K_I, K_D1, K_D2):
        x, gi = 1j * s["omega"], j.gain * m["K_theta"] * K_I
        return gi / (j.J_ef_max * x**3 + (j.B_ef + j.b + j.gain * K_D2) * x**2 + j.gain * K_D1 * x + gi)

    t_ours = T(*(o[3] for o in ours))
    t_paper = T(*(NP["pdf"][k][3] for k in ("K_I", "K_D1", "K_D2")))
    p = gripper_tracking_run
    NIK.check(
        "(K_I4 = {}, K_D2 = {}): max |e4| = {} rad after the first period, rms {} rad, "
        "peak command {} M_max. "
        "This equals the linear prediction `|1 - T(j2π)| π/12` = {} rad (|T| = {}, phase {}°)",
        ours[0][3],
        ours[2][3],
        g["max_abs_error_rad"][3],
        g["rms_error_joint4_rad"],
        g["peak_torque_over_M_max"][3],
        abs(1 - t_ours) * s["amplitude"],
        abs(t_ours),
        np.degrees(np.angle(t_ours)),
    )
    NIK.check(
        "tracks with a {}° lag. With Table 2's gains ({}, {}) the error is {} rad "
        "(rms {} rad; prediction {}, "
        "|T| = {}, phase {}°)",
        -np.degrees(np.angle(t_ours)),
        NP["pdf"]["K_I"][3],
        NP["pdf"]["K_D2"][3],
        p["max_abs_error_rad"][3],
        p["rms_error_joint4_rad"],
        abs(1 - t_paper) * s["amplitude"],
        abs(t_paper),
        np.degrees(np.angle(t_paper)),
    )
    NIK.check(
        "which is {} % of the amplitude ({} % with Table 2's gains)",
        100 * abs(1 - t_ours),
        100 * abs(1 - t_paper),
    )
