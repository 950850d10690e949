"""The ``pid_pdf`` method: per-joint PID and PDF designs, the coupled robot's steps, sweep points."""

from __future__ import annotations

import time

import numpy as np

from servosynth.errors import DesignFailure, InputError
from servosynth.methods.base import Method
from servosynth.methods.pid_pdf.design import NikolicDesign, NikolicStructure
from servosynth.methods.pid_pdf.spec import PidPdfPaper, PidPdfSpec
from servosynth.results import Outcome, Requirement, VerificationResult
from servosynth.synthesis.pid_pdf import (
    design_joint,
    pdf_K_I_schedule,
    pdf_max_K_I_nlp,
    pdf_step,
    pid_step,
)


def joint_models(spec):
    """Joint models: joints 1-3 on the three-segment robot, joint 4 on the robot with the gripper."""
    m = spec.method
    q0 = np.asarray(spec.plant.start_pose, float)
    robot = spec.plant.build()
    poses = [q0, q0 + m.step]
    joints = [robot.joint_model(i, poses) for i in range(3)]
    if m.gripper:
        rg = spec.plant.build(gripper=True)
        joints.append(rg.joint_model(3, [np.r_[p, 0.0] for p in poses]))
    return joints


def _design_kwargs(m):
    return dict(
        step=m.step,
        zeta=m.zeta,
        p3_factor=m.p3_factor,
        K_theta=m.K_theta,
        theta_d_max=m.theta_d_max,
        c=m.K_D1_factor,
        zeta_i=m.zeta_i,
        overshoot_tol=m.overshoot_tol,
    )


def _synth(spec) -> dict:
    m = spec.method
    t0 = time.perf_counter()
    joints = joint_models(spec)
    t_models = time.perf_counter() - t0
    out_joints, gains, timings, rows = [], {}, {"joint_models": t_models}, []
    worst_re = -np.inf
    for j in joints:
        try:
            d = design_joint(j, **_design_kwargs(m))
        except ValueError as exc:
            raise DesignFailure(f"{j.name}: {exc}") from None
        if not np.isfinite(d.pdf.K_I) or d.pdf.K_I <= 0 or d.pid.K_D <= 0 or d.pdf.K_D2 <= 0:
            raise DesignFailure(f"{j.name}: no admissible gains (K_D {d.pid.K_D:.3g}, K_D2 {d.pdf.K_D2:.3g})")
        for k, v in d.seconds.items():
            timings[f"{j.name}.{k}"] = v
        nlp = None
        if m.nlp_cross_check:
            nlp = pdf_max_K_I_nlp(j, d.pdf.K_D1, d.pdf.K_D2, m.step, m.overshoot_tol, K_theta=m.K_theta)
            timings[f"{j.name}.pdf_K_I_nlp"] = nlp.seconds
        sched = pdf_K_I_schedule(
            j, d.pdf.K_D1, d.pdf.K_D2, m.schedule_steps, d.pdf.K_I, m.overshoot_tol, m.K_theta
        )
        timings[f"{j.name}.K_I_schedule"] = sched.seconds
        for name, v in (("K_P", d.pid.K_P), ("K_I", d.pid.K_I), ("K_D", d.pid.K_D)):
            gains[f"{j.name}.pid.{name}"] = v
        gains[f"{j.name}.pid.omega_n"] = d.pid.omega_n
        for name, v in (("K_I", d.pdf.K_I), ("K_D1", d.pdf.K_D1), ("K_D2", d.pdf.K_D2)):
            gains[f"{j.name}.pdf.{name}"] = v
        out_joints.append(
            {
                "name": j.name,
                "motor": j.motor.name,
                "pid": {"K_P": d.pid.K_P, "K_I": d.pid.K_I, "K_D": d.pid.K_D, "omega_n": d.pid.omega_n},
                "pdf": {"K_I": d.pdf.K_I, "K_D1": d.pdf.K_D1, "K_D2": d.pdf.K_D2},
                "J_ef": [j.J_ef_min, j.J_ef_max],
                "B_ef": j.B_ef,
                "b": j.b,
                "pid_peak_torque_Nm": d.pid.peak_torque,
                "pdf_K_I_limit": d.pdf.K_I_search.limit,
                "pdf_K_I_nlp": None
                if nlp is None
                else {
                    "K_I": nlp.K_I,
                    "status": nlp.status,
                    "iterations": nlp.iterations,
                    "active": nlp.active,
                },
                "K_I_schedule": {
                    "steps_rad": sched.steps.tolist(),
                    "K_I": sched.K_I.tolist(),
                    "limits": list(sched.limits),
                    "fixed_K_I_overshoot": sched.fixed_overshoot.tolist(),
                    "scheduled_overshoot": sched.scheduled_overshoot.tolist(),
                },
            }
        )
        rows.append(j)
    if m.coupled_K_I:
        from servosynth.verification.nikolic import coupled_K_I_sweep, pdf_servos

        t0 = time.perf_counter()
        use = out_joints if m.coupled_K_I_with_gripper else out_joints[:3]
        robot = spec.plant.build(gripper=len(use) == 4)
        q0 = np.zeros(robot.n_joints)
        q0[:3] = spec.plant.start_pose
        q1 = q0.copy()
        q1[:3] += m.step  # the gripper joint holds still
        servos = pdf_servos(
            robot,
            [o["pdf"]["K_I"] for o in use],
            [o["pdf"]["K_D1"] for o in use],
            [o["pdf"]["K_D2"] for o in use],
            q0,
            m.K_theta,
            m.gravity_feedforward,
        )
        try:
            _, log = coupled_K_I_sweep(robot, servos, q0, q1, m.t_final, [0, 1, 2], m.overshoot_tol, 1.5)
        except ValueError as exc:
            raise DesignFailure(str(exc)) from None
        for o, entry in zip(out_joints[:3], log, strict=True):
            o["pdf_single_joint_K_I"] = o["pdf"]["K_I"]
            o["pdf"]["K_I"] = entry["K_I"]
            o["pdf_K_I_limit"] = f"{entry['limit']} (coupled robot)"
            gains[f"{o['name']}.pdf.K_I"] = entry["K_I"]
        timings["pdf_K_I_coupled_sweep"] = time.perf_counter() - t0
    for j, o in zip(rows, out_joints, strict=True):
        lin = {}
        p, f = o["pid"], o["pdf"]
        for tag, J in (("J_ef_max", j.J_ef_max), ("J_ef_min", j.J_ef_min)):
            rp = pid_step(j, p["K_P"], p["K_I"], p["K_D"], m.step, J, m.K_theta)
            rf = pdf_step(j, f["K_I"], f["K_D1"], f["K_D2"], m.step, J, m.K_theta)
            lin[tag] = {
                "pid": {"overshoot": rp.overshoot, "settling_time_s": rp.settling_time()},
                "pdf": {"overshoot": rf.overshoot, "settling_time_s": rf.settling_time()},
            }
            s = j.gain * m.K_theta
            pid_poles = np.roots([J, j.B_ef + j.b + s * p["K_D"], s * p["K_P"], s * p["K_I"]])
            worst_re = max(worst_re, float(pid_poles.real.max()))
            worst_re = max(worst_re, float(np.roots(_pdf_char(j, f, J, m.K_theta)).real.max()))
        o["single_joint_linear"] = lin
    req = {}
    if spec.requirements.overshoot is not None:
        worst = max(o["single_joint_linear"]["J_ef_max"]["pdf"]["overshoot"] for o in out_joints)
        # the bisection on K_I lands within round-off of the limit it bisects against
        req["overshoot"] = Requirement(
            worst,
            spec.requirements.overshoot,
            bool(worst <= spec.requirements.overshoot + 1e-12),
            "PDF, single-joint linear step at J_ef max; coupled robot in verify",
        )
    return {
        "method": "pid_pdf",
        "gains": gains,
        "cost": None,
        "spectral_radius": worst_re,
        "spectral_radius_meaning": "max real part of the single-joint closed-loop poles (PID and PDF, "
        "J_ef min and max), 1/s; not a discrete spectral radius",
        "status": "design complete",
        "requirements": req,
        "joints": out_joints,
        "timings_s": timings,
        "notes": [
            "J_ef range over the start and target pose of the design step (the reading that reproduces "
            "the paper's gains)",
            "PID derivative kick of a step is dropped (D acts on qd_d - qd); P kick sets ω_n",
            "K_D1 = c M_max R / (K_i θ_d max), c = K_D1_factor (eq (27) is misprinted)",
        ],
    }


def _pdf_char(j, pdf: dict, J: float, K_theta: float = 1.0):
    """Characteristic polynomial of eq (23) (K_θ on the integral path only)."""
    g = j.gain
    return [J, j.B_ef + j.b + g * pdf["K_D2"], g * pdf["K_D1"], g * K_theta * pdf["K_I"]]


def _summary(design: NikolicDesign) -> str:
    lines = [
        "method: pid_pdf (Nikolić & Milivojević)",
        "  joint   motor    J_ef min..max kg·m²     "
        "PID K_P    K_I     K_D  ω_n rad/s |  PDF K_I    K_D1    K_D2  (K_I bound)",
    ]
    for j in design.joints:
        p, f = j.pid, j.pdf
        lines.append(
            f"  {j.name:<7} {j.motor:<7} {j.J_ef[0]:.4e}..{j.J_ef[1]:.4e} "
            f"{p.K_P:8.3f} {p.K_I:7.3f} {p.K_D:7.3f} {p.omega_n:7.4f} | "
            f"{f.K_I:8.1f} {f.K_D1:7.2f} {f.K_D2:7.3f}  ({j.pdf_K_I_limit})"
        )
        if j.pdf_K_I_nlp:
            n = j.pdf_K_I_nlp
            lines.append(f"          NLP cross-check K_I = {n.K_I:.1f} ({n.status}, {n.active} active)")
        s = j.K_I_schedule
        lines.append(
            "          K_I schedule: "
            + ", ".join(f"{a:g} rad→{k:.0f}" for a, k in zip(s.steps_rad, s.K_I, strict=True))
        )
    lines.append("  timings: " + ", ".join(f"{k} {v:.2f}" for k, v in design.timings_s.items()))
    return "\n".join(lines)


def gain_arrays(g, names):
    """PID (K_P, K_I, K_D) and PDF (K_I, K_D1, K_D2) gains of the joints ``names``, one array each."""
    try:
        pid = [np.array([g[f"{n}.pid.{k}"] for n in names]) for k in ("K_P", "K_I", "K_D")]
        pdf = [np.array([g[f"{n}.pdf.{k}"] for n in names]) for k in ("K_I", "K_D1", "K_D2")]
    except KeyError as exc:
        raise InputError("gains", f"missing {exc.args[0]}") from None
    return pid, pdf


def _verify(spec, gains: dict) -> tuple[dict, dict]:
    """Coupled-robot steps (forward: J_ef1 max at the target; reverse: J_ef1 min), PID vs PDF, sinusoid."""
    from servosynth.verification.nikolic import check_claims

    m = spec.method
    robot = spec.plant.build()
    pid, pdf = gain_arrays(gains, robot.joint_names)
    q0 = np.asarray(spec.plant.start_pose, float)
    res = check_claims(
        robot, pid, pdf, q0, q0 + m.step, m.t_final, m.K_theta, m.gravity_feedforward, m.overshoot_tol
    )
    if m.gripper:
        from servosynth.verification.nikolic import gripper_tracking

        rg = spec.plant.build(gripper=True)
        pid4, pdf4 = gain_arrays(gains, rg.joint_names)
        res["gripper_sinusoid"] = gripper_tracking(
            rg,
            pdf4,
            np.r_[q0, 0.0],
            m.sinusoid.amplitude,
            m.sinusoid.omega,
            m.sinusoid.t_final,
            m.K_theta,
            m.gravity_feedforward,
        )
    if m.coupled_schedule_steps:
        from servosynth.verification.nikolic import coupled_K_I_schedule, pdf_servos

        with_g = m.gripper and m.coupled_K_I_with_gripper
        rs = spec.plant.build(gripper=with_g)
        pid_s, pdf_s = gain_arrays(gains, rs.joint_names)
        qs = np.zeros(rs.n_joints)
        qs[:3] = q0
        servos = pdf_servos(rs, *pdf_s, qs, m.K_theta, m.gravity_feedforward)
        res["coupled_K_I_schedule"] = coupled_K_I_schedule(
            rs, servos, qs, m.coupled_schedule_steps, m.t_final, (0, 1, 2), m.overshoot_tol
        )
        res["timings_s"]["coupled_K_I_schedule"] = res["coupled_K_I_schedule"]["wall_time_s"]
    req = {
        "pdf_aperiodic_forward": Requirement(
            None,
            None,
            bool(res["claims"]["pdf_aperiodic_forward"]),
            "paper's claim: PDF steps without overshoot",
        ),
        "pid_overshoots_forward": Requirement(
            None,
            None,
            bool(res["claims"]["pid_overshoots_forward"]),
            "paper's claim: saturated PID overshoots",
        ),
    }
    if spec.requirements.overshoot is not None:
        v = float(max(res["runs"]["forward"]["pdf"]["overshoot"]))
        req["overshoot"] = Requirement.upper(v, spec.requirements.overshoot, "PDF, coupled forward step")
    return res, req


CONTROL_LAW = (
    "per joint i, motor voltage u_i from the joint angle q_i and its rate (rad, rad/s), K_theta V/rad: "
    "PID u = K_P K_theta (q_d - q) + K_I K_theta ∫(q_d - q) dt - K_D K_theta q̇ (the D term on the rate, no "
    "derivative kick); PDF u = K_D1 K_I K_theta ∫(q_d - q) dt - K_D1 q - K_D2 q̇ (eq 23), both clipped at "
    "the voltage of the motor's largest torque M_max; gains named <joint>.pid.K_P, <joint>.pdf.K_I, ..."
)


class PidPdf(Method):
    """Nikolić and Milivojević's per-joint PID and PDF laws; the structure is the joints they are for."""

    kind = "pid_pdf"
    title = "PID by pole placement versus pseudo-derivative feedback (Nikolić, Milivojević)"
    Spec = PidPdfSpec
    Paper = PidPdfPaper
    Design = NikolicDesign
    plants = ("nikolic_rzryry",)
    requirements = frozenset({"overshoot"})
    slow_sweep = True

    def check(self, spec) -> None:
        m, p = spec.method, spec.paper
        if spec.sample_time is not None:
            raise ValueError("sample_time: method pid_pdf is continuous-time: it reads no sample time")
        if spec.verification.model_fields_set:
            raise ValueError(
                f"verification.{sorted(spec.verification.model_fields_set)[0]}: method pid_pdf does not read "
                "the verification section (its verify runs the coupled robot's steps and sinusoid)"
            )
        joints = 4 if m.gripper else 3
        if p is not None:
            for k in ("K_I", "K_D1", "K_D2"):
                lst = getattr(p.pdf, k)
                if lst is not None and len(lst) > joints:
                    raise ValueError(
                        f"paper.pdf.{k}: {len(lst)} values for the {joints} joints designed "
                        f"(method.gripper is {str(m.gripper).lower()})"
                    )

    def structure(self, spec) -> NikolicStructure:
        return NikolicStructure(joints=list(spec.plant.build(gripper=spec.method.gripper).joint_names))

    def synth(self, spec) -> NikolicDesign:
        t0 = time.perf_counter()
        r = _synth(spec)
        failed = [k for k, q in r["requirements"].items() if not q.passed]
        return NikolicDesign(
            structure=self.structure(spec),
            gains=r["gains"],
            cost=None,
            spectral_radius=r["spectral_radius"],
            spectral_radius_meaning=r["spectral_radius_meaning"],
            status=r["status"],
            outcome=Outcome.REQUIREMENT_FAILED if failed else Outcome.OK,
            success=True,
            requirements=r["requirements"],
            control_law=CONTROL_LAW,
            timings_s={**r["timings_s"], "total": time.perf_counter() - t0},
            failure=("requirement failed: " + ", ".join(failed)) if failed else None,
            joints=r["joints"],
            notes=r["notes"],
        )

    def summary(self, design: NikolicDesign) -> str:
        return _summary(design)

    def verify(self, spec, design) -> VerificationResult:
        t0 = time.perf_counter()
        law = self.gains_of(spec, design)
        res, req = _verify(spec, law.gains)
        timings = {**res.pop("timings_s", {}), "total": time.perf_counter() - t0}
        return VerificationResult(self.kind, dict(law.gains), req, timings, res)

    def verify_summary(self, result: VerificationResult) -> str:
        from servosynth.verification.nikolic import claims_table

        return claims_table({**result.extra, "timings_s": result.timings_s})

    def evaluate_point(self, spec, design, options) -> dict:
        from servosynth.verification.nikolic import pdf_servos, simulate_step

        md = spec.method
        robot = spec.plant.build()
        _, pdf = gain_arrays(self.gains_of(spec, design).gains, robot.joint_names)
        q0 = np.asarray(spec.plant.start_pose, float)
        q1 = q0 + md.step
        servos = pdf_servos(robot, *pdf, q0, md.K_theta, md.gravity_feedforward)
        sol, sm = simulate_step(
            robot, servos, q0, q1, md.t_final, output_dt=md.t_final / 1500, rtol=1e-6, atol=1e-8
        )
        nan = float("nan")
        if sol.diverged or not np.all(np.isfinite(sol.q)):
            return {
                "stable": False,
                "limit_cycle_amplitude": nan,
                "steady_state_error": nan,
                "overshoot": nan,
                "peak_effort": nan,
            }
        tail = sol.t >= 0.8 * md.t_final
        return {
            "stable": bool(sol.stats.get("success", True) and np.all(np.isfinite(sm.settling_time))),
            "limit_cycle_amplitude": float(0.5 * np.max(np.ptp(sol.q[tail], axis=0)))
            if tail.sum() >= 3
            else nan,
            "steady_state_error": float(np.max(np.abs(sol.q[-1] - q1))),
            "overshoot": float(np.max(sm.overshoot)),
            "peak_effort": float(np.max(sm.peak_torque_ratio)),
        }

    def report_sections(self, spec, design, ctx) -> list:
        from servosynth.methods.pid_pdf.report import report_sections

        return report_sections(self, spec, design, ctx)

    def paper_rows(self, spec, design, ctx) -> list:
        from servosynth.methods.pid_pdf.report import paper_rows

        return paper_rows(spec, design, ctx)
