"""Report sections and paper rows of a ``delayed_output_lq`` design (Kim's eq (5), eq (11), Table 1)."""

from __future__ import annotations

import math

import numpy as np

from servosynth.methods.delayed_output_lq.design import KimDesign
from servosynth.methods.delayed_output_lq.problems import controller, sampled_loop, simulate_loop
from servosynth.synthesis.delayed_output import DelayedOutputController


def report_sections(method, spec, design: KimDesign, ctx) -> list:
    """Plant, design result, plant set and Pareto front, requirement checklist, linear against
    nonlinear responses, describing function and limit cycles (with Table 1 when the spec gives it)."""
    import matplotlib.pyplot as plt

    from servosynth.blocks import Figure, Section, bode, fig_png, requirements_table, ss_tf, table
    from servosynth.synthesis.describing_function import predict_limit_cycles
    from servosynth.verification.references import Step
    from servosynth.verification.tuning import simulated_limit_cycle

    plant = spec.plant.build()
    u_unit, y_unit = spec.plant.io_units()
    d, T = design, design.structure.T
    c = controller(design)
    out = []

    poles = np.linalg.eigvals(plant.A)
    w = np.geomspace(1e-1, 0.999 * np.pi / T * 10, 400)
    friction = ", ".join(f"{f.name} {f.level:.4g} N·m" for f in plant.friction) or "none"
    out.append(
        Section(
            "Plant",
            (
                f"{spec.plant.model}: {plant.n_states} states, input in {u_unit}, output in "
                f"{y_unit}; Coulomb friction elements: {friction}.",
                table(
                    ("pole", "real (1/s)", "imag (rad/s)"),
                    [(i + 1, p.real, p.imag) for i, p in enumerate(poles)],
                ),
                Figure(
                    fig_png(
                        bode([("G(s) = C (sI − A)⁻¹ B", ss_tf(plant.A, plant.B, plant.C))], w, "Plant u → y")
                    ),
                    "Plant frequency response",
                ),
            ),
        )
    )

    paper_gains = (spec.paper.gains if spec.paper is not None else None) or {}
    pe = d.paper
    s = d.solver
    header = ("quantity", "servosynth") + (("paper's gains under the same cost",) if paper_gains else ())
    rows = [(k, v, paper_gains.get(k)) for k, v in d.gains.items()]
    rows += [
        (
            "cost J = sum z'Wz (Kim eq 8)" if paper_gains else "cost J = sum z'Wz",
            d.cost,
            pe.cost if pe else None,
        ),
        ("spectral radius", d.spectral_radius, pe.spectral_radius if pe else None),
    ]
    if not paper_gains:
        rows = [row[:2] for row in rows]
    out.append(
        Section(
            "Design result",
            (
                table(header, rows),
                table(
                    (
                        "solver",
                        "status",
                        "iterations",
                        "|∇L|",
                        "starts converged",
                        "wall time (s)",
                        "ρ bound",
                        "bound active",
                        "initial condition",
                    ),
                    [
                        (
                            s.name,
                            d.status,
                            s.iterations,
                            s.lagrangian_gradient_norm,
                            f"{s.n_converged}/{s.n_starts}",
                            s.wall_time_s,
                            d.max_spectral_radius,
                            d.constraint_active,
                            d.initial_condition,
                        )
                    ],
                ),
                f"Outcome: {d.outcome.value}" + (f" ({d.failure})" if d.failure else "") + ".",
                f"Spectral-radius bound: {d.max_spectral_radius_reason}.",
                f"Control law: {d.control_law}",
            ),
        )
    )

    if len(d.plant_set or []) > 1 or d.pareto:
        out.append(_plant_set_section(d, y_unit))

    v = spec.verification
    ver = method.verify(spec, design).to_json()
    ctx["verify"] = ver
    out.append(
        Section(
            "Requirement checklist",
            (
                requirements_table(
                    [
                        ("linear sampled loop (synth)", d.requirements),
                        ("nonlinear sampled-data loop (verify)", ver.get("requirements")),
                    ]
                ),
            ),
        )
    )

    n = int(math.ceil(v.t_final / T))
    y_lin = sampled_loop(plant, d.structure).step_response(c.gains, n + 1) * v.step
    t_lin = np.arange(n + 1) * T
    loop = v.loop_options()
    nl = simulate_loop(spec, c, Step(v.step), output_dt=T / 4)
    nf = simulate_loop(spec, c, Step(v.step), loop=loop.replace(friction=False), output_dt=T / 4)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.step(t_lin, y_lin, where="post", label="linear sampled loop (at kT)", lw=1)
    a1.plot(nf.t, nf.y, label="continuous plant, ZOH, no friction", lw=1)
    a1.plot(nl.t, nl.y, label="continuous plant, ZOH, sticking friction", lw=1)
    a1.axhline(v.step, color="k", ls=":", lw=0.8)
    a1.set_ylabel(f"y ({y_unit})")
    a1.legend(fontsize=7)
    a1.set_title(f"{v.step:g} {y_unit} step")
    a2.step(nl.t, nl.u, where="post", lw=0.8, label="u with friction")
    a2.step(nf.t, nf.u, where="post", lw=0.8, label="u without friction")
    a2.set_xlabel("t (s)")
    a2.set_ylabel(f"u ({u_unit})")
    a2.legend(fontsize=7)
    st, e = ver.get("step", {}), ver.get("steady_state_error", {})
    out.append(
        Section(
            "Linear versus nonlinear sampled-data responses",
            (
                Figure(
                    fig_png(fig),
                    "Step response: linear sampled loop, and the continuous plant with/without friction",
                ),
                table(
                    ("scenario", "overshoot", "settling time (s)", "peak effort", "steady-state error"),
                    [
                        (
                            "nonlinear step",
                            st.get("overshoot"),
                            st.get("settling_time"),
                            st.get("peak_effort"),
                            e.get("step"),
                        ),
                        ("nonlinear ramp", None, None, None, e.get("ramp")),
                        ("linear step", d.linear_step.overshoot, d.linear_step.settling_time, None, None),
                    ],
                ),
                f"Simulator: {ver.get('simulation', {}).get('solver', '—')}, "
                f"{ver.get('simulation', {}).get('n_friction_events', '—')} friction events.",
            ),
        )
    )

    if plant.friction:
        blocks = []
        sim = ver["limit_cycle"]["simulated"]
        rows = []
        for fe in plant.friction:
            an = predict_limit_cycles(plant, c, cut=fe.name)
            blocks.append(
                Figure(fig_png(an.plot()), f"Describing-function loci, loop cut at the {fe.name} friction")
            )
            rows += [
                (
                    fe.name,
                    p.omega,
                    p.M,
                    p.M_volts if np.isfinite(p.M_volts) else None,
                    p.M1,
                    "stable" if p.stable else "unstable",
                )
                for p in an
            ] or [(fe.name, None, None, None, 0.0, "no intersection")]
        rows.append(
            (
                "simulated (every friction element)" if len(plant.friction) > 1 else "simulated",
                sim.get("omega"),
                None,
                None,
                sim.get("amplitude") if sim.get("present") else 0.0,
                "present" if sim.get("present") else "none",
            )
        )
        blocks.append(
            table(
                (
                    "limit cycle at",
                    "ω (rad/s)",
                    "M (N·m)",
                    "M (motor V)",
                    f"M1 ({y_unit})",
                    "kind",
                ),
                rows,
            )
        )
        table1 = spec.paper.table1 if spec.paper is not None else {}
        t1rows = []
        for name, entry in table1.items():
            cl = DelayedOutputController.from_dict(d.structure.sampled, entry.gains)
            pr = predict_limit_cycles(plant, cl, cut=spec.paper.friction_element).stable
            p = max(pr, key=lambda q: q.M1) if pr else None
            lc = simulated_limit_cycle(plant, cl, step_amplitude=v.step)
            t1rows.append((name, entry, p, lc))
        if t1rows:
            df = "{0.omega} / {0.M_volts} / {0.M1}"
            blocks.append(
                table(
                    (
                        "gains",
                        "DF ω",
                        "DF M (V)",
                        "DF M1",
                        "paper DF ω / M / M1",
                        "simulated M1",
                        "simulated ω",
                        "paper measured M1",
                    ),
                    [
                        (
                            nm,
                            p and p.omega,
                            p and p.M_volts,
                            p and p.M1,
                            df.format(en.describing_function),
                            lc.amplitude if lc.present else 0.0,
                            lc.omega if lc.present else None,
                            en.actual_system.M1 if en.actual_system else None,
                        )
                        for nm, en, p, lc in t1rows
                    ],
                    "Table 1 of the paper: the gain sets through our describing function and simulator",
                )
            )
        ctx["table1"] = t1rows
        out.append(Section("Describing function and limit cycles", tuple(blocks)))
    return out


def _plant_set_section(d: KimDesign, y_unit: str):
    import matplotlib.pyplot as plt

    from servosynth.blocks import Figure, Section, fig_png, table

    members = d.plant_set or []
    names = list(dict.fromkeys(k for p in members for k in p.requirements))
    rows = []
    for p in members:
        lc = p.predicted_limit_cycle.M1 if p.predicted_limit_cycle else None
        q = p.requirements
        rows.append(
            (
                p.label,
                p.cost,
                p.spectral_radius,
                lc,
                *[
                    ("pass" if q[k].passed else "FAIL") + f" ({q[k].value:.4g})" if k in q else "—"
                    for k in names
                ],
            )
        )
    blocks = [
        f"Objective: the {d.objective} cost over {len(members)} plants; "
        f"worst plant {d.worst_plant}. "
        f"Verdict: {d.verdict}.",
        table(
            ("plant", "cost J", "spectral radius", f"predicted M1 ({y_unit})", *names),
            rows,
            "every plant of the set at the design's gains (linear sampled loop, describing function)",
        ),
    ]
    if d.binding:
        blocks.append(
            table(
                ("binding requirement", "plant", "multiplier", "where"),
                [(b.requirement, b.plant, b.multiplier, b.where) for b in d.binding],
            )
        )
    front = d.pareto or []
    if d.pareto_note:
        blocks.append(f"Pareto front: {d.pareto_note}.")
    if front:
        ok = [p for p in front if p.success]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot([p.worst_M1 for p in ok], [p.objective_value for p in ok], "o-")
        ax.set_xlabel(f"worst predicted limit-cycle amplitude M1 ({y_unit})")
        ax.set_ylabel("cost J")
        ax.set_yscale("log")
        ax.set_title("Pareto front: cost against predicted limit cycle")
        blocks.append(
            Figure(fig_png(fig), "Pareto front of cost against the predicted limit-cycle amplitude")
        )
        blocks.append(
            table(
                ("M1 bound", "cost", "worst M1", "status", "gains"),
                [
                    (
                        p.M1_bound,
                        p.objective_value,
                        p.worst_M1,
                        p.status,
                        ", ".join(f"{k} {v:.4g}" for k, v in p.gains.items()),
                    )
                    for p in front
                ],
            )
        )
    return Section("Plant set and Pareto front", tuple(blocks))


def paper_rows(spec, design: KimDesign, ctx) -> list:
    """Eq (5)'s printed ZOH, Table 1's describing-function columns and eq (11)'s gains against ours."""
    from servosynth.blocks import PaperRow, relative_row

    rows = []
    z = spec.paper.eq5
    if z is not None:
        Phi, Gamma = spec.plant.build().discretize(design.structure.T)
        keep = [j for j in range(Phi.shape[1]) if j + 1 not in z.misprinted_columns]
        dPhi = float(np.max(np.abs(np.asarray(z.Phi)[:, keep] - Phi[:, keep])))
        dGam = float(np.max(np.abs(np.asarray(z.Gamma) - Gamma[:, 0])))
        for what, d in (("Φ (columns not misprinted)", dPhi), ("Γ", dGam)):
            verdict = "pass" if d <= z.tolerance else "FAIL"
            rows.append(
                PaperRow(
                    f"eq (5) {what}: largest |printed − exact ZOH|",
                    0.0,
                    d,
                    f"≤ {z.tolerance:g}",
                    verdict,
                    "exact ZOH of the plant built from the physical parameters",
                )
            )
    tol = spec.paper.describing_function_tolerance
    for name, en, p, lc in ctx.get("table1", []):
        df = en.describing_function
        for key in ("omega", "M_volts", "M1"):
            rows.append(
                relative_row(f"{name} DF {key}", getattr(df, key), getattr(p, key) if p else None, tol)
            )
        if en.actual_system is not None:
            rows.append(
                PaperRow(
                    f"{name} limit cycle on the real joint, M1",
                    en.actual_system.M1,
                    lc.amplitude if lc.present else 0.0,
                    "—",
                    "info",
                    "paper: hardware measurement; servosynth: simulated model",
                )
            )
    for k, v in (spec.paper.gains or {}).items():
        rows.append(
            PaperRow(
                f"eq (11) gain {k}",
                v,
                design.gains.get(k),
                "—",
                "info",
                "not expected to reproduce: eq (11) is not a stationary point of cost (8)",
            )
        )
    return rows
