"""Report sections and paper rows of a ``pid_pdf`` design (section 3's PID gains, Table 2's PDF gains)."""

from __future__ import annotations

import numpy as np

from servosynth.methods.pid_pdf.design import NikolicDesign
from servosynth.methods.pid_pdf.method import gain_arrays, joint_models


def report_sections(method, spec, design: NikolicDesign, ctx) -> list:
    """Joint models, the design per joint against the paper, K_I schedules, PID against PDF on the
    linear single joints and the coupled robot, the requirement checklist."""
    import matplotlib.pyplot as plt

    from servosynth.blocks import Figure, Section, bode, fig_png, requirements_table, table, timings_table

    joints = design.joints
    models = {j.name: j for j in joint_models(spec)}
    w = np.geomspace(1e-2, 1e3, 400)
    rows, systems = [], []
    for jr in joints:
        jm = models.get(jr.name)
        if jm is None:
            continue
        J = jr.J_ef[1]
        den = [J, jr.B_ef + jr.b, 0.0]
        rows.append(
            (
                jr.name,
                jr.motor,
                jr.J_ef[0],
                J,
                jr.B_ef,
                jr.b,
                ", ".join(f"{p:.4g}" for p in np.roots(den)),
            )
        )
        systems.append(
            (f"{jr.name} at J_ef max", lambda s, jm=jm, den=den: complex(jm.gain / np.polyval(den, s)))
        )
    out = [
        Section(
            "Plant",
            (
                "Motor-side joint models (motor, gear, reflected link inertia); "
                "the simulations use the coupled robot.",
                table(
                    (
                        "joint",
                        "motor",
                        "J_ef min",
                        "J_ef max (kg·m²)",
                        "B_ef (N·m·s/rad)",
                        "b",
                        "poles at J_ef max (1/s)",
                    ),
                    rows,
                ),
                Figure(
                    fig_png(bode(systems, w, "Joint frequency response (volts → rad)")),
                    "Joint frequency responses",
                ),
            ),
        )
    ]
    gp = spec.paper
    grows = []
    for i, jr in enumerate(joints):
        for kind in ("pid", "pdf"):
            for k, v in getattr(jr, kind).model_dump().items():
                lst = None
                if gp is not None:
                    lst = gp.omega_n if k == "omega_n" else getattr(getattr(gp, kind), k, None)
                grows.append((jr.name, kind.upper(), k, v, lst[i] if lst and i < len(lst) else None))
    nlp = [
        (
            jr.name,
            jr.pdf_K_I_nlp.K_I if jr.pdf_K_I_nlp else None,
            jr.pdf_K_I_nlp.status if jr.pdf_K_I_nlp else None,
            jr.pdf_K_I_limit,
        )
        for jr in joints
    ]
    schedules = [
        table(
            ("step (rad)", "scheduled K_I", "overshoot with fixed K_I", "overshoot scheduled"),
            list(
                zip(
                    *(
                        getattr(jr.K_I_schedule, k)
                        for k in ("steps_rad", "K_I", "fixed_K_I_overshoot", "scheduled_overshoot")
                    ),
                    strict=True,
                )
            ),
            f"{jr.name}: K_I schedule over the step size",
        )
        for jr in joints
        if jr.K_I_schedule
    ]
    out.append(
        Section(
            "Design result",
            (
                f"Status: {design.status} (outcome {design.outcome.value}).",
                table(("joint", "controller", "gain", "servosynth", "paper"), grows),
                table(
                    ("joint", "K_I by NLP", "NLP status", "K_I limited by"),
                    nlp,
                    "PDF K_I cross-check (CasADi NLP)",
                ),
                *schedules,
                *[f"Note: {n}" for n in design.notes],
                f"Control law: {design.control_law}",
                timings_table(design.timings_s),
            ),
        )
    )
    lin_rows = [
        (
            jr.name,
            tag,
            d["pid"].overshoot,
            d["pdf"].overshoot,
            d["pid"].settling_time_s,
            d["pdf"].settling_time_s,
        )
        for jr in joints
        for tag, d in jr.single_joint_linear.items()
    ]
    blocks = [
        table(
            ("joint", "inertia", "PID overshoot", "PDF overshoot", "PID settling (s)", "PDF settling (s)"),
            lin_rows,
            "single-joint linear loops",
        )
    ]
    if not ctx["quick"]:
        from servosynth.verification.nikolic import pdf_servos, pid_servos, simulate_step

        md = spec.method
        robot = spec.plant.build()
        pid, pdf = gain_arrays(design.gains, robot.joint_names)
        q0 = np.asarray(spec.plant.start_pose, float)
        q1 = q0 + md.step
        fig, axes = plt.subplots(robot.n_joints, 1, figsize=(8, 2.2 * robot.n_joints), sharex=True)
        axes = np.atleast_1d(axes)
        mrows = []
        for kind, make, g in (("PID", pid_servos, pid), ("PDF", pdf_servos, pdf)):
            sv = make(robot, *g, q0, md.K_theta, md.gravity_feedforward)
            sol, sm = simulate_step(
                robot, sv, q0, q1, md.t_final, output_dt=md.t_final / 1500, rtol=1e-6, atol=1e-8
            )
            for i, ax in enumerate(axes):
                ax.plot(sol.t, sol.q[:, i], label=kind)
                ax.set_ylabel(f"{robot.joint_names[i]} (rad)")
            for i in range(robot.n_joints):
                mrows.append(
                    (
                        robot.joint_names[i],
                        kind,
                        sm.overshoot[i],
                        sm.settling_time[i],
                        sm.peak_torque_ratio[i],
                    )
                )
        axes[0].legend(fontsize=8)
        axes[0].set_title(f"coupled robot, {md.step:g} rad step of every joint, torque saturation")
        axes[-1].set_xlabel("t (s)")
        blocks.append(Figure(fig_png(fig), "PID versus PDF on the coupled robot"))
        blocks.append(
            table(
                ("joint", "controller", "overshoot", "2 % settling (s)", "peak |M| / M_max"),
                sorted(mrows),
                "coupled nonlinear robot",
            )
        )
    else:
        blocks.append("Quick report: the coupled-robot simulations were skipped (`--quick`).")
    out.append(Section("PID versus PDF: linear and nonlinear responses", tuple(blocks)))
    out.append(Section("Requirement checklist", (requirements_table([("design", design.requirements)]),)))
    return out


def paper_rows(spec, design: NikolicDesign, ctx) -> list:
    """Section 3's PID gains and ω_n, Table 2's PDF gains against ours, per joint."""
    from servosynth.blocks import PaperRow, relative_row

    p = spec.paper
    tol = p.tolerances
    rows = []
    for i, jr in enumerate(design.joints):
        n = jr.name
        for k in ("K_P", "K_I", "K_D"):
            lst = getattr(p.pid, k)
            if lst and i < len(lst):
                note = (
                    "paper's ω_n3 is inconsistent with its joint-3 gains (papers' README)" if i == 2 else ""
                )
                rows.append(relative_row(f"{n} PID {k}", lst[i], getattr(jr.pid, k), tol.pid, note))
        if p.omega_n and i < len(p.omega_n):
            rows.append(relative_row(f"{n} PID ω_n", p.omega_n[i], jr.pid.omega_n, tol.pid))
        for k in ("K_D1", "K_D2"):
            lst = getattr(p.pdf, k)
            if lst and i < len(lst):
                rows.append(relative_row(f"{n} PDF {k}", lst[i], getattr(jr.pdf, k), tol.pdf_K_D))
        lst = p.pdf.K_I
        if lst and i < len(lst):
            if i + 1 in tol.pdf_K_I_joints:
                rows.append(relative_row(f"{n} PDF K_I", lst[i], jr.pdf.K_I, tol.pdf_K_I_joints_1_4))
            else:
                rows.append(
                    PaperRow(
                        f"{n} PDF K_I",
                        lst[i],
                        jr.pdf.K_I,
                        "—",
                        "info",
                        "not reproduced with our models; see examples/nikolic_rzryry.md",
                    )
                )
    return rows
