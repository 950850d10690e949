"""Shared fixtures: the bundled examples by name, and computations several test modules read.

``example`` gives a bundled spec as a mapping; the session-scoped fixtures return cached functions, so a
design or a simulation runs once per session however many modules ask for it (test_notes reads the same
results as the unit tests).
"""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
import yaml

from tests.support import example_data, light_example, run_cli


@pytest.fixture
def example():
    """``example(name)``: the mapping of a bundled example spec (a fresh copy you may change)."""
    return example_data


@pytest.fixture
def spec_file(tmp_path):
    """``spec_file(data, name="spec.yaml")``: write a spec mapping to a file in ``tmp_path``."""

    def write(data: dict, name: str = "spec.yaml") -> Path:
        p = tmp_path / name
        p.write_text(yaml.safe_dump(data, sort_keys=False))
        return p

    return write


@pytest.fixture(scope="session")
def kang_design():
    """``kang_design(which, surrogate, lmi)``: the Kang design of the example's ``paper[which]``
    parameters (``"discrete_design"`` or ``"continuous_design"``) on the arm with that surrogate."""
    from servosynth.plants.kang_scara import KangScara, surrogate_parasitics
    from servosynth.synthesis.robust_deterministic import design

    paper = example_data("kang_scara")["paper"]

    @functools.cache
    def get(which: str = "discrete_design", surrogate: str = "butterworth", lmi: bool = False):
        p = paper[which]
        robot = KangScara(parasitics=surrogate_parasitics(pattern=surrogate))
        return design(robot, p["Q"], p["gamma0"], p["gamma1"], p["epsilon"], p["rho"], lmi=lmi)

    return get


@pytest.fixture(scope="session")
def kang_linear(kang_design):
    """``kang_linear(surrogate)``: for both designs on the extended arm without payload (the worst
    frozen configuration): linear μ*/μ with ρ = 0 (``lin``) and with the law linearised at z = 0
    (``rho``), Khalil's μ bound over the 7 x 2 frozen grid, the (3.12) bounds; and ``digital``, the
    discrete design's sampled radii [γ1, γ1 + delay, linearised, linearised + delay]."""
    import numpy as np

    from servosynth.plants.kang_scara import MU_PAPER, KangScara, surrogate_parasitics
    from servosynth.synthesis.robust_deterministic import frozen_forms, khalil_mu_bound, linear_mu_star
    from servosynth.synthesis.robust_deterministic import sampled_spectral_radius as radius

    ex = example_data("kang_scara")
    ds = ex["paper"]["discrete_design"]

    @functools.cache
    def get(surrogate: str = "butterworth"):
        robot = KangScara(parasitics=surrogate_parasitics(pattern=surrogate))
        ((_, _, s),) = frozen_forms(robot, [0.0], [0.0])
        grid = [f for *_, f in frozen_forms(robot, np.linspace(0, np.pi, 7), ex["plant"]["payload_range"])]
        out = {"form": s}
        for w in ("continuous_design", "discrete_design"):
            d = kang_design(w, surrogate, lmi=True)
            out[w] = {
                "lin": linear_mu_star(s, d.Kbar, d.gamma1) / MU_PAPER,
                "rho": linear_mu_star(s, d.Kbar, d.linearised_gain) / MU_PAPER,
                "khalil": khalil_mu_bound(grid, d.Kbar, d.gamma1)[0],
                "lyapunov": d.rho_bound_lyapunov,
                "lmi": d.rho_bound_lmi,
            }
        d = kang_design("discrete_design", surrogate, lmi=True)
        out["digital"] = [
            radius(s, d.Kbar, g, ds["sample_time"], dl)
            for g in (d.gamma1, d.linearised_gain)
            for dl in (0.0, ds["computational_delay"])
        ]
        return out

    return get


@pytest.fixture(scope="session")
def kang_task_run(kang_design):
    """``kang_task_run(scale, surrogate)``: ``(unstable, rms joint velocities of the final dwell or
    None, t_diverged)`` of the continuous (Fig. 5) design on the example's pick-and-place task with
    the parasitic time constants scaled by ``scale`` (verification/kang.py's criterion)."""
    import numpy as np

    from servosynth.plants.kang_scara import KangScara, surrogate_parasitics
    from servosynth.verification.kang import PickAndPlace, instability, simulate_task

    t = example_data("kang_scara")["method"]["task"]
    task = PickAndPlace(tuple(map(tuple, t["waypoints"])), tuple(t["durations"]))

    @functools.cache
    def run(scale: float, surrogate: str = "butterworth"):
        robot = KangScara(parasitics=surrogate_parasitics(pattern=surrogate))
        sol = simulate_task(robot, kang_design("continuous_design", surrogate), task, scale=scale)
        unstable, _ = instability(sol, task)
        late = sol.t >= task.t_final - 0.4
        rms = None if sol.diverged else np.sqrt(np.mean(sol.qd[late] ** 2, axis=0))
        return unstable, rms, sol.t_diverged

    run.task = task
    return run


@pytest.fixture(scope="session")
def kang_mu_star(kang_design, kang_task_run):
    """verification.kang.mu_star_simulation of the Fig. 5 design (Butterworth surrogate) from the
    bracket (5, √30): one geometric bisection step, 5.2332 μ. Its runs are the notes' 5, 5.23, 5.48 μ."""
    import numpy as np

    from servosynth.plants.kang_scara import KangScara
    from servosynth.verification.kang import mu_star_simulation

    d = kang_design("continuous_design")
    return mu_star_simulation(KangScara(), d, kang_task_run.task, lo=5.0, hi=float(np.sqrt(30.0)), steps=1)


@pytest.fixture(scope="session")
def nikolic_claims():
    """``nikolic_claims(gravity_feedforward)``: verification.nikolic.check_claims with the paper's
    gains (section 3 PID, Table 2 PDF), all joints stepped 1 rad from upright and back."""
    import numpy as np

    from servosynth.plants.nikolic import nikolic_robot
    from servosynth.verification.nikolic import check_claims

    ex = example_data("nikolic_rzryry")
    paper, m = ex["paper"], ex["method"]
    pid = [np.array(paper["pid"][k][:3], float) for k in ("K_P", "K_I", "K_D")]
    pdf = [np.array(paper["pdf"][k][:3], float) for k in ("K_I", "K_D1", "K_D2")]
    q0 = np.asarray(ex["plant"]["start_pose"], float)

    @functools.cache
    def get(gravity_feedforward: bool = False):
        return check_claims(
            nikolic_robot(),
            pid,
            pdf,
            q0,
            q0 + m["step"],
            m["t_final"],
            m["K_theta"],
            gravity_feedforward,
            m["overshoot_tol"],
        )

    return get


@pytest.fixture(scope="session")
def nikolic_designs():
    """Single-joint PID and PDF designs of joints 1-3 (three segments) and 4 (gripper), the example's
    method parameters, J_ef over the start and the target pose of the 1 rad step."""
    import numpy as np

    from servosynth.plants.nikolic import nikolic_robot
    from servosynth.synthesis.pid_pdf import design_joint

    m = example_data("nikolic_rzryry")["method"]
    q0 = np.zeros(3)
    r, rg = nikolic_robot(), nikolic_robot(gripper=True)
    joints = [r.joint_model(i, [q0, q0 + m["step"]]) for i in range(3)]
    joints.append(rg.joint_model(3, [np.zeros(4), np.r_[q0 + m["step"], 0.0]]))
    names = ("step", "zeta", "p3_factor", "K_theta", "theta_d_max", "zeta_i", "overshoot_tol")
    kw = {k: m[k] for k in names} | {"c": m["K_D1_factor"]}
    return [design_joint(j, **kw) for j in joints]


@pytest.fixture(scope="session")
def nikolic_gripper_schedule(nikolic_designs):
    """pdf_K_I_schedule of the (saturation-bound) gripper joint over the example's schedule steps, the
    fixed K_I being the 1 rad design's."""
    from servosynth.synthesis.pid_pdf import pdf_K_I_schedule

    d = nikolic_designs[3]
    steps = example_data("nikolic_rzryry")["method"]["schedule_steps"]
    return pdf_K_I_schedule(d.joint, d.pdf.K_D1, d.pdf.K_D2, steps, fixed_K_I=d.pdf.K_I)


@pytest.fixture(scope="session")
def nikolic_nlp(nikolic_designs):
    """The IPOPT cross-check of K_I (pdf_max_K_I_nlp) for the four single-joint PDF designs."""
    from servosynth.synthesis.pid_pdf import pdf_max_K_I_nlp

    m = example_data("nikolic_rzryry")["method"]
    return [
        pdf_max_K_I_nlp(d.joint, d.pdf.K_D1, d.pdf.K_D2, m["step"], m["overshoot_tol"])
        for d in nikolic_designs
    ]


@pytest.fixture(scope="session")
def gripper_tracking_run():
    """Joint 4 tracking the section 4.2 sinusoid with Table 2's PDF gains (joints 1-3 hold upright)."""
    import numpy as np

    from servosynth.plants.nikolic import nikolic_robot
    from servosynth.verification.nikolic import gripper_tracking

    ex = example_data("nikolic_rzryry")
    paper, m = ex["paper"], ex["method"]
    pdf = [np.array(paper["pdf"][k][:4], float) for k in ("K_I", "K_D1", "K_D2")]
    s = m["sinusoid"]
    return gripper_tracking(
        nikolic_robot(gripper=True), pdf, np.zeros(4), s["amplitude"], s["omega"], s["t_final"], m["K_theta"]
    )


@pytest.fixture(scope="session")
def cli_design(tmp_path_factory):
    """``cli_design(name)``: ``(spec file, synth process, gains file)`` of ``light_example(name)``,
    ``servosynth synth SPEC --out gains.json`` run once per session (Kim about 2 s, Kang and Nikolić
    about 10 s each)."""

    @functools.cache
    def get(name: str):
        tmp = tmp_path_factory.mktemp(f"cli-{name}")
        spec = tmp / f"{name}.yaml"
        spec.write_text(yaml.safe_dump(light_example(name), sort_keys=False))
        out = tmp / "gains.json"
        return spec, run_cli("synth", spec, "--out", out), out

    return get
