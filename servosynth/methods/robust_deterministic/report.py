"""Report sections and paper rows of a ``robust_deterministic`` design (Γ*, μ*, the payload range)."""

from __future__ import annotations

import numpy as np

from servosynth.plants.kang_scara import MU_PAPER


def _gamma_figure(r):
    import matplotlib.pyplot as plt

    from servosynth.blocks import interval

    fig, ax = plt.subplots(figsize=(7, 2.6))
    finite = [x for iv in [r["Gamma_1"], *r["Gamma_2"], *r["Gamma_star"]] for x in iv if x is not None]
    top = 1.5 * max(finite + [r["gains"]["gamma1"], 1.0])
    for y, (_name, ivs) in enumerate((("Γ1", [r["Gamma_1"]]), ("Γ2", r["Gamma_2"]), ("Γ*", r["Gamma_star"]))):
        for lo, hi in ivs:
            ax.plot([lo, top if hi is None else hi], [y, y], lw=6, solid_capstyle="butt")
            ax.annotate(interval((lo, hi)), (lo, y + 0.2), fontsize=8)
    ax.axvline(r["gains"]["gamma1"], color="k", ls="--", lw=1, label=f"γ1 = {r['gains']['gamma1']:g}")
    ax.set_yticks([0, 1, 2], ["Γ1", "Γ2", "Γ*"])
    ax.set_xlim(0, top)
    ax.set_ylim(-0.5, 2.7)
    ax.set_xlabel("γ")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Γ-sets (right end at the axis limit = unbounded)")
    return fig


def _mu_figure(r, paper):
    import matplotlib.pyplot as plt

    mu = r["mu_star_in_units_of_mu"]
    fig, ax = plt.subplots(figsize=(7, 3))
    names = ["theory bound", "linear (ρ = 0)", "linearised ρ"]
    vals = [mu["bound"], mu["linear"], mu["linear_with_rho_linearised"]]
    ax.barh(names, vals, color="tab:blue")
    if mu.get("simulation"):
        lo, hi = mu["simulation"]
        ax.barh(["simulation"], [hi - lo], left=[lo], color="tab:orange")
    if paper is not None and paper.mu_star_stable_scale and paper.mu_star_unstable_scale:
        lo, hi = paper.mu_star_stable_scale, paper.mu_star_unstable_scale
        ax.axvspan(lo, hi, color="grey", alpha=0.2, label=f"paper: stable at {lo:g}×, unstable at {hi:g}×")
        ax.legend(fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel(f"μ* / {MU_PAPER:g} s")
    ax.set_title("μ* three ways")
    return fig


def report_sections(method, spec, design, ctx) -> list:
    from servosynth.blocks import (
        Figure,
        Section,
        bode,
        fig_png,
        interval,
        requirements_table,
        table,
        timings_table,
    )

    r = design.to_json()
    robot = spec.plant.build()
    par = robot.parasitics
    w = np.geomspace(1e1, 1e6, 400)
    rows, systems = [], []
    for kind, j, g in par.blocks():
        p = g.poles
        rows.append((kind, j + 1, g.order, float(np.min(np.abs(p.real))), float(np.max(np.abs(p)))))
        systems.append(
            (f"{kind} {j + 1}", lambda s, g=g: complex(np.polyval(g.num, s) / np.polyval(g.den, s)))
        )
    out = [
        Section(
            "Plant",
            (
                f"Rigid two-link arm (M(θ), Coriolis, Coulomb {robot.params.coulomb1:g} and "
                f"{robot.params.coulomb2:g} N·m) with parasitic blocks: {par.note}. μ = {r.get('mu'):.4g} s.",
                table(
                    ("parasitic block", "joint", "order", "slowest |Re p| (1/s)", "fastest |p| (rad/s)"), rows
                ),
                Figure(
                    fig_png(bode(systems, w, "Parasitic dynamics")),
                    "Frequency responses of the parasitic blocks",
                ),
                table(
                    ("inertia eigenvalue range (kg·m²)", "B_o (1/(kg·m²))", "β"),
                    [(interval(r["inertia_eigenvalue_range"]), r["B_o"], r["beta"])],
                ),
            ),
        )
    ]
    lmi = r.get("rho_lmi_solver") or {}
    sim = r["mu_star"]["simulation"]
    out.append(
        Section(
            "Design result",
            (
                f"Status: {r.get('status')} (outcome {r['outcome']}). Riccati residual "
                f"{r.get('riccati_residual'):.3g}; LMI for the ρ bound: "
                f"{lmi.get('status', '—') if isinstance(lmi, dict) else lmi}.",
                table(
                    ("quantity", "value"),
                    [
                        ("Γ1", interval(r["Gamma_1"])),
                        ("Γ2", " ∪ ".join(interval(i) for i in r["Gamma_2"])),
                        ("Γ*", " ∪ ".join(interval(i) for i in r["Gamma_star"]) or "∅"),
                        ("ρ bound (Lyapunov P)", r["rho_bound"]["lyapunov"]),
                        ("ρ bound (LMI P)", r["rho_bound"]["lmi"]),
                        ("μ* theory bound (s)", r["mu_star"]["bound"]),
                        ("μ* linear, ρ = 0 (s)", r["mu_star"]["linear"]),
                        ("μ* by simulation (s)", None if sim is None else interval(sim)),
                    ],
                ),
                table(("gain", "value"), list(r["gains"].items())),
                table(
                    ("assumption / condition", "holds", "margin", "detail"),
                    [
                        (k, v["holds"], v["margin"], v.get("detail", ""))
                        for k, v in {**r.get("assumptions", {}), **r.get("conditions", {})}.items()
                    ],
                ),
                f"Control law: {r['control_law']}",
                timings_table(r.get("timings_s", {})),
            ),
        )
    )
    out.append(
        Section(
            "Γ-sets and μ*",
            (
                Figure(fig_png(_gamma_figure(r)), "Γ1, Γ2 and Γ* with the chosen γ1"),
                Figure(fig_png(_mu_figure(r, spec.paper)), "μ* three ways"),
            ),
        )
    )
    blocks = []
    dg = r.get("digital")
    if dg:
        blocks.append(
            table(
                ("sampled linear loop (worst frozen configuration)", "spectral radius"),
                list(dg.items()),
                f"ZOH at T = {spec.sample_time:g} s, "
                f"computational delay {spec.method.computational_delay:g} s",
            )
        )
    runs = r.get("mu_star_simulation_runs") or []
    if runs:
        blocks.append(
            table(
                ("μ scale", "unstable", "reason", "wall time (s)"),
                runs,
                "nonlinear pick-and-place runs of the μ* bisection",
            )
        )
    if not ctx["quick"]:
        ver = method.verify(spec, design.gains)
        ctx["verify"] = ver
        blocks.append(
            table(
                ("pick-and-place", "stable", "max |e| (rad)", "max |τ| (N·m)", "reason"),
                [
                    (
                        k,
                        v["stable"],
                        ", ".join(f"{x:.3g}" for x in v["max_abs_error_rad"]),
                        ", ".join(f"{x:.3g}" for x in v["max_abs_torque_Nm"]),
                        v["reason"],
                    )
                    for k, v in ver.extra["runs"].items()
                ],
            )
        )
    else:
        blocks.append("Quick report: the nonlinear pick-and-place simulations were skipped (`--quick`).")
    out.append(Section("Linear versus nonlinear sampled-data responses", tuple(blocks)))
    ver = ctx.get("verify")
    out.append(
        Section(
            "Requirement checklist",
            (
                requirements_table(
                    [
                        ("design", r.get("requirements")),
                        ("pick-and-place simulation", ver.requirements if ver else None),
                    ]
                ),
            ),
        )
    )
    return out


def paper_rows(spec, design, ctx) -> list:
    from servosynth.blocks import PaperRow, interval, relative_row

    p, r = spec.paper, design.to_json()
    rows = []
    if p.mu is not None:
        rows.append(relative_row("μ (s)", p.mu, r.get("mu"), 1e-6, "surrogate built to match the stated μ"))
    if p.Gamma_star_lower is not None:
        lo = r["Gamma_star"][0][0] if r["Gamma_star"] else None
        rows.append(relative_row("Γ* lower end", p.Gamma_star_lower, lo, p.Gamma_star_tolerance))
    sim = r["mu_star_in_units_of_mu"].get("simulation")
    if p.mu_star_stable_scale is not None and p.mu_star_unstable_scale is not None:
        a, b = p.mu_star_stable_scale, p.mu_star_unstable_scale
        if sim is None:
            rows.append(PaperRow("μ*/μ by simulation", f"({a:g}, {b:g})", None, "—", "info", "not simulated"))
        else:
            ok = sim[0] >= a and sim[1] <= b
            rows.append(
                PaperRow(
                    "μ*/μ by simulation",
                    f"stable at {a:g}, unstable at {b:g}",
                    interval(sim),
                    "bracket inside",
                    "pass" if ok else "FAIL",
                    "our bracket must show stable at ≥ the paper's stable scale and unstable at ≤ "
                    "its unstable scale",
                )
            )
    ver = ctx.get("verify")
    if p.payload_max is not None and ver is not None:
        rows.append(
            PaperRow(
                "stable for payloads 0 … payload_max (kg)",
                p.payload_max,
                spec.plant.payload_range[1],
                "stable both ends",
                "pass" if ver.passed else "FAIL",
                "pick-and-place with and without the payload (sampled, with the spec's delay)",
            )
        )
    return rows
