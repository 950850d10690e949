"""Report sections and paper rows of a ``robust_deterministic`` design (Γ*, μ*, the payload range)."""

from __future__ import annotations

import numpy as np

from servosynth.methods.robust_deterministic.design import KangDesign
from servosynth.plants.kang_scara import MU_PAPER


def _gamma_figure(d: KangDesign):
    import matplotlib.pyplot as plt

    from servosynth.blocks import interval

    fig, ax = plt.subplots(figsize=(7, 2.6))
    gamma1 = d.gains["gamma1"]
    finite = [x for iv in [d.Gamma_1, *d.Gamma_2, *d.Gamma_star] for x in iv if x is not None]
    top = 1.5 * max(finite + [gamma1, 1.0])
    for y, (_name, ivs) in enumerate((("Γ1", [d.Gamma_1]), ("Γ2", d.Gamma_2), ("Γ*", d.Gamma_star))):
        for lo, hi in ivs:
            ax.plot([lo, top if hi is None else hi], [y, y], lw=6, solid_capstyle="butt")
            ax.annotate(interval((lo, hi)), (lo, y + 0.2), fontsize=8)
    ax.axvline(gamma1, color="k", ls="--", lw=1, label=f"γ1 = {gamma1:g}")
    ax.set_yticks([0, 1, 2], ["Γ1", "Γ2", "Γ*"])
    ax.set_xlim(0, top)
    ax.set_ylim(-0.5, 2.7)
    ax.set_xlabel("γ")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Γ-sets (right end at the axis limit = unbounded)")
    return fig


def _mu_figure(d: KangDesign, paper):
    import matplotlib.pyplot as plt

    mu = d.mu_star_in_units_of_mu
    fig, ax = plt.subplots(figsize=(7, 3))
    names = ["theory bound", "linear (ρ = 0)", "linearised ρ"]
    vals = [mu.bound, mu.linear, mu.linear_with_rho_linearised]
    ax.barh(names, vals, color="tab:blue")
    if mu.simulation:
        lo, hi = mu.simulation
        ax.barh(["simulation"], [hi - lo], left=[lo], color="tab:orange")
    if paper is not None and paper.mu_star_stable_scale and paper.mu_star_unstable_scale:
        lo, hi = paper.mu_star_stable_scale, paper.mu_star_unstable_scale
        ax.axvspan(lo, hi, color="grey", alpha=0.2, label=f"paper: stable at {lo:g}×, unstable at {hi:g}×")
        ax.legend(fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel(f"μ* / {MU_PAPER:g} s")
    ax.set_title("μ* three ways")
    return fig


def report_sections(method, spec, design: KangDesign, ctx) -> list:
    """Plant and parasitics, design result, Γ-sets and μ*, the digital loop and the pick-and-place runs,
    the requirement checklist."""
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

    d = design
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
                f"{robot.params.coulomb2:g} N·m) with parasitic blocks: {par.note}. μ = {d.mu:.4g} s.",
                table(
                    ("parasitic block", "joint", "order", "slowest |Re p| (1/s)", "fastest |p| (rad/s)"), rows
                ),
                Figure(
                    fig_png(bode(systems, w, "Parasitic dynamics")),
                    "Frequency responses of the parasitic blocks",
                ),
                table(
                    ("inertia eigenvalue range (kg·m²)", "B_o (1/(kg·m²))", "β"),
                    [(interval(d.inertia_eigenvalue_range), d.B_o, d.beta)],
                ),
            ),
        )
    ]
    lmi = d.rho_lmi_solver or {}
    sim = d.mu_star.simulation
    out.append(
        Section(
            "Design result",
            (
                f"Status: {d.status} (outcome {d.outcome.value}). Riccati residual "
                f"{d.riccati_residual:.3g}; LMI for the ρ bound: "
                f"{lmi.get('status', '—') if isinstance(lmi, dict) else lmi}.",
                table(
                    ("quantity", "value"),
                    [
                        ("Γ1", interval(d.Gamma_1)),
                        ("Γ2", " ∪ ".join(interval(i) for i in d.Gamma_2)),
                        ("Γ*", " ∪ ".join(interval(i) for i in d.Gamma_star) or "∅"),
                        ("ρ bound (Lyapunov P)", d.rho_bound.lyapunov),
                        ("ρ bound (LMI P)", d.rho_bound.lmi),
                        ("μ* theory bound (s)", d.mu_star.bound),
                        ("μ* linear, ρ = 0 (s)", d.mu_star.linear),
                        ("μ* by simulation (s)", None if sim is None else interval(sim)),
                    ],
                ),
                table(("gain", "value"), list(d.gains.items())),
                table(
                    ("assumption / condition", "holds", "margin", "detail"),
                    [(k, v.holds, v.margin, v.detail) for k, v in {**d.assumptions, **d.conditions}.items()],
                ),
                f"Control law: {d.control_law}",
                timings_table(d.timings_s),
            ),
        )
    )
    out.append(
        Section(
            "Γ-sets and μ*",
            (
                Figure(fig_png(_gamma_figure(d)), "Γ1, Γ2 and Γ* with the chosen γ1"),
                Figure(fig_png(_mu_figure(d, spec.paper)), "μ* three ways"),
            ),
        )
    )
    blocks = []
    if d.digital:
        blocks.append(
            table(
                ("sampled linear loop (worst frozen configuration)", "spectral radius"),
                list(d.digital.items()),
                f"ZOH at T = {d.structure.sample_time:g} s, "
                f"computational delay {d.structure.computational_delay:g} s",
            )
        )
    runs = d.mu_star_simulation_runs
    if runs:
        blocks.append(
            table(
                ("μ scale", "unstable", "reason", "wall time (s)"),
                runs,
                "nonlinear pick-and-place runs of the μ* bisection",
            )
        )
    if not ctx["quick"]:
        ver = method.verify(spec, design)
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
                        ("design", d.requirements),
                        ("pick-and-place simulation", ver.requirements if ver else None),
                    ]
                ),
            ),
        )
    )
    return out


def paper_rows(spec, design: KangDesign, ctx) -> list:
    """μ, Γ*'s lower end, the μ* bracket by simulation and the stable payload range against the paper."""
    from servosynth.blocks import PaperRow, interval, relative_row

    p, d = spec.paper, design
    rows = []
    if p.mu is not None:
        rows.append(relative_row("μ (s)", p.mu, d.mu, 1e-6, "surrogate built to match the stated μ"))
    if p.Gamma_star_lower is not None:
        lo = d.Gamma_star[0][0] if d.Gamma_star else None
        rows.append(relative_row("Γ* lower end", p.Gamma_star_lower, lo, p.Gamma_star_tolerance))
    sim = d.mu_star_in_units_of_mu.simulation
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
