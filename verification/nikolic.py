"""PID and PDF joint servos on Nikolić & Milivojević's coupled RzRyRy robot: step responses, claims, K_I.

I. Ž. Nikolić, I. Milivojević, "Application of Pseudo-Derivative Feedback in Industrial Robots
Controllers", Facta Universitatis 2(8), 1998. Every joint has its own servo in the paper's controller
units (K_θ V/rad, motor volts u); the robot's input is the joint torque command ``N K_i u / R`` and
saturation is ``|u| ≤ M_max R / K_i`` (``torque_limit = N M_max`` for :func:`simulate_robot`).
Derivative kick: the PID's D term acts on ``qd_d - qd`` (a step's Dirac impulse is dropped, as the
saturating motor delivers none of it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from servosynth.plants.nikolic import NikolicRobot
from servosynth.verification.references import Sinusoid, Step
from servosynth.verification.robot import RobotSolution, simulate_robot


@dataclass(frozen=True)
class JointServos:
    """Decentralised PID or PDF servos for all joints of ``robot`` (gains in controller units).

    ``kind="pid"``: ``u = K_θ (K_P e + K_I ∫e + K_D (qd_d - qd))``.
    ``kind="pdf"``: ``u = K_θ K_I ∫e - K_D1 q - K_D2 qd`` (eq (29); ``K_P`` unused, ``K_D`` = K_D1,
    ``K_D2`` the tacho gain). ``gravity_feedforward`` adds ``G(q_meas)`` to the joint torque.
    The integrators start where the robot rests at ``q0`` with the command it needs there.
    """

    robot: NikolicRobot
    kind: str
    K_P: np.ndarray
    K_I: np.ndarray
    K_D: np.ndarray
    K_D2: np.ndarray
    q0: np.ndarray
    K_theta: float = 1.0
    gravity_feedforward: bool = False

    @property
    def n_states(self) -> int:
        return self.robot.n_joints

    @property
    def volts_to_torque(self) -> np.ndarray:
        N = self.robot.params.N
        return np.array([N * m.K_i / m.R for m in self.robot.motors])

    def initial_state(self) -> np.ndarray:
        hold = np.zeros(self.n_states) if self.gravity_feedforward else self.robot.gravity(self.q0)
        u_hold = hold / self.volts_to_torque
        if self.kind == "pdf":
            u_hold = u_hold + self.K_D * self.q0
        return u_hold / (self.K_theta * self.K_I)

    def derivative(self, t, xc, q_meas, qd_meas, ref):
        return ref[0] - q_meas

    def volts(self, xc, q_meas, qd_meas, ref) -> np.ndarray:
        k = self.K_theta
        if self.kind == "pid":
            return k * (self.K_P * (ref[0] - q_meas) + self.K_I * xc + self.K_D * (ref[1] - qd_meas))
        return k * self.K_I * xc - self.K_D * q_meas - self.K_D2 * qd_meas

    def output(self, t, xc, q_meas, qd_meas, ref):
        tau = self.volts_to_torque * self.volts(xc, q_meas, qd_meas, ref)
        if self.gravity_feedforward:
            tau = tau + self.robot.gravity(q_meas)
        return tau


def pid_servos(robot, K_P, K_I, K_D, q0, K_theta=1.0, gravity_feedforward=False) -> JointServos:
    z = np.zeros(robot.n_joints)
    a = [np.asarray(x, float) for x in (K_P, K_I, K_D)]
    return JointServos(robot, "pid", *a, z, np.asarray(q0, float), K_theta, gravity_feedforward)


def pdf_servos(robot, K_I, K_D1, K_D2, q0, K_theta=1.0, gravity_feedforward=False) -> JointServos:
    z = np.zeros(robot.n_joints)
    a = [np.asarray(x, float) for x in (K_I, K_D1, K_D2)]
    return JointServos(robot, "pdf", z, a[0], a[1], a[2], np.asarray(q0, float), K_theta, gravity_feedforward)


@dataclass(frozen=True)
class CoupledStepMetrics:
    """Step figures of every joint of the coupled robot, with its torque peaks.

    Unlike :class:`servosynth.verification.checks.StepMetrics` (one response, band exit interpolated),
    these are arrays over the joints and the settling time is the first output time after the last
    sample outside the band.

    Attributes
    ----------
    overshoot : ndarray
        Fraction of the step per joint.
    settling_time : ndarray
        2 % settling time per joint, s (inf if still outside the band at the end).
    peak_torque_ratio : ndarray
        Peak |M| / M_max of the command's stall torque.
    peak_motor_torque_ratio : ndarray
        Peak electromagnetic torque ``τ/N - b N q̇`` over M_max.
    saturated : ndarray
        bool, the command reached the limit.
    """

    overshoot: np.ndarray
    settling_time: np.ndarray
    peak_torque_ratio: np.ndarray
    peak_motor_torque_ratio: np.ndarray
    saturated: np.ndarray


def coupled_step_metrics(sol: RobotSolution, robot: NikolicRobot, q0, q1) -> CoupledStepMetrics:
    """Overshoot, 2 % settling time and peak torque of every joint for a step ``q0 -> q1``."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    d = q1 - q0
    safe = np.where(d != 0, d, 1.0)
    rel = (sol.q - q0) / safe
    over = np.where(d != 0, np.maximum(0.0, rel.max(axis=0) - 1.0), 0.0)
    out = np.abs(sol.q - q1) > 0.02 * np.abs(safe)
    ts = np.array(
        [
            sol.t[min(np.nonzero(out[:, i])[0][-1] + 1, len(sol.t) - 1)] if out[:, i].any() else 0.0
            for i in range(robot.n_joints)
        ]
    )
    if out[-1].any():
        ts = np.where(out[-1], np.inf, ts)
    Mmax = np.array([m.M_max for m in robot.motors])
    M_cmd = sol.tau / robot.params.N  # stall torque of the command (equals K_i i at rest)
    em = robot.motor_torque(sol.tau, sol.qd)
    peak = np.abs(M_cmd).max(axis=0) / Mmax
    return CoupledStepMetrics(over, ts, peak, np.abs(em).max(axis=0) / Mmax, peak >= 1.0 - 1e-9)


def simulate_step(
    robot: NikolicRobot, servos: JointServos, q0, q1, t_final: float, saturate: bool = True, **kw
) -> tuple[RobotSolution, CoupledStepMetrics]:
    """Step all joints from ``q0`` to ``q1`` (rad) at t = 0 on the coupled robot."""
    lim = robot.torque_limit() if saturate else None
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    sol = simulate_robot(robot, servos, Step(q1 - q0, 0.0, q0), t_final, torque_limit=lim, q0=q0, **kw)
    return sol, coupled_step_metrics(sol, robot, q0, q1)


def simulate_sinusoid(
    robot: NikolicRobot,
    servos: JointServos,
    q0,
    joint: int,
    amplitude: float,
    omega: float,
    t_final: float,
    **kw,
) -> RobotSolution:
    """Hold ``q0`` and track ``q0[joint] + amplitude sin(omega t)`` on ``joint``."""
    a = np.zeros(robot.n_joints)
    a[joint] = amplitude
    ref = Sinusoid(a, omega, offset=np.asarray(q0, float))
    return simulate_robot(robot, servos, ref, t_final, torque_limit=robot.torque_limit(), q0=q0, **kw)


def largest_K_I_coupled(
    robot: NikolicRobot,
    servos: JointServos,
    joint: int,
    q0,
    q1,
    t_final: float,
    overshoot_tol: float = 1e-3,
    K_hi: float = 1e4,
    rtol: float = 1e-2,
    torque: str = "command",
    all_joints: bool = False,
    K_lo: float = 0.0,
) -> tuple[float, str, int, float]:
    """Bisection for the largest K_I of ``joint`` (others fixed) with no overshoot and no saturation.

    Saturation is judged with the limit lifted (so the measure is monotone) on the command's stall
    torque (``torque="command"``) or on the electromagnetic torque ``τ/N - b N q̇``
    (``"electromagnetic"``, larger while braking). With ``all_joints`` every joint must stay aperiodic
    and unsaturated, not only ``joint``; ``K_lo`` is a K_I known to be admissible.
    Returns (K_I, limiting condition, simulations, seconds).
    """
    t0 = time.perf_counter()

    def check(K):
        K_I = servos.K_I.copy()
        K_I[joint] = K
        s = JointServos(**{**servos.__dict__, "K_I": K_I})
        _, m = simulate_step(
            robot, s, q0, q1, t_final, saturate=False, output_dt=t_final / 1500, rtol=1e-6, atol=1e-8
        )
        peak = m.peak_torque_ratio if torque == "command" else m.peak_motor_torque_ratio
        sel = slice(None) if all_joints else joint
        return bool(np.all(m.overshoot[sel] <= overshoot_tol)), bool(np.all(peak[sel] <= 1.0))

    lo, hi, it = K_lo, K_hi, 0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        ok = check(mid)
        it += 1
        lo, hi = (mid, hi) if all(ok) else (lo, mid)
    ok = check(hi)
    return lo, ("overshoot" if not ok[0] else "saturation"), it + 1, time.perf_counter() - t0


def _metrics_dict(m: CoupledStepMetrics) -> dict:
    return {
        "overshoot": m.overshoot.tolist(),
        "settling_time_s": m.settling_time.tolist(),
        "peak_torque_over_M_max": m.peak_torque_ratio.tolist(),
        "peak_electromagnetic_torque_over_M_max": m.peak_motor_torque_ratio.tolist(),
        "saturated": m.saturated.tolist(),
    }


def check_claims(
    robot: NikolicRobot, pid, pdf, q0, q1, t_final, K_theta=1.0, gravity_feedforward=False, overshoot_tol=1e-3
) -> dict:
    """The paper's claims on the coupled robot with saturation: PID overshoots; PDF is aperiodic and faster.

    ``forward`` steps ``q0 -> q1`` (for the paper's upright start joint 1 ends at its J_ef max, joint 2 at
    its J_ef min); ``reverse`` steps back ``q1 -> q0`` (joint 1 ends at J_ef min, joint 2 at J_ef max).
    ``pid`` = (K_P, K_I, K_D), ``pdf`` = (K_I, K_D1, K_D2), arrays over the joints.
    """
    runs, timings = {}, {}
    for name, a, b in (("forward", q0, q1), ("reverse", q1, q0)):
        runs[name] = {}
        for kind, make, g in (("pid", pid_servos, pid), ("pdf", pdf_servos, pdf)):
            t0 = time.perf_counter()
            s = make(robot, *g, a, K_theta, gravity_feedforward)
            sol, m = simulate_step(robot, s, a, b, t_final, output_dt=t_final / 1500, rtol=1e-6, atol=1e-8)
            runs[name][kind] = _metrics_dict(m)
            runs[name][kind]["solver_success"] = bool(sol.stats.get("success", True))
            timings[f"{name}.{kind}"] = time.perf_counter() - t0
    claims = {}
    for name, r in runs.items():
        po, fo = np.array(r["pid"]["overshoot"]), np.array(r["pdf"]["overshoot"])
        ps, fs = np.array(r["pid"]["settling_time_s"]), np.array(r["pdf"]["settling_time_s"])
        claims[f"pid_overshoots_{name}"] = bool(np.any(po > overshoot_tol))
        claims[f"pdf_aperiodic_{name}"] = bool(np.all(fo <= overshoot_tol))
        claims[f"pdf_faster_{name}"] = bool(np.all(fs < ps))
        claims[f"pdf_overshooting_joints_{name}"] = [
            robot.joint_names[i] for i in np.nonzero(fo > overshoot_tol)[0]
        ]
    return {"runs": runs, "claims": claims, "timings_s": timings, "joint_names": list(robot.joint_names)}


def gripper_tracking(
    robot, pdf, q0, amplitude, omega, t_final, K_theta=1.0, gravity_feedforward=False
) -> dict:
    """Joint 4 tracks ``amplitude sin(omega t)`` with PDF while joints 1-3 hold ``q0`` (section 4.2)."""
    t0 = time.perf_counter()
    s = pdf_servos(robot, *pdf, q0, K_theta, gravity_feedforward)
    sol = simulate_sinusoid(
        robot, s, q0, 3, amplitude, omega, t_final, output_dt=t_final / 1500, rtol=1e-6, atol=1e-8
    )
    e = sol.tracking_error()
    late = sol.t >= 2 * np.pi / omega  # after the first period
    return {
        "amplitude_rad": amplitude,
        "omega_rad_s": omega,
        "max_abs_error_rad": np.abs(e[late]).max(axis=0).tolist(),
        "rms_error_joint4_rad": float(np.sqrt(np.mean(e[late, 3] ** 2))),
        "peak_torque_over_M_max": (
            np.abs(sol.tau / robot.params.N).max(axis=0) / np.array([m.M_max for m in robot.motors])
        ).tolist(),
        "wall_time_s": time.perf_counter() - t0,
    }


def claims_table(result: dict) -> str:
    """Step-response table (overshoot, 2 % settling, peak |M|/M_max) for PID and PDF per joint."""
    names = result["joint_names"]
    lines = ["coupled robot, all joints stepped together, saturation on:"]
    lines.append(
        f"  {'run':<8} {'joint':<7} {'PID os %':>8} {'ts s':>7} {'M/Mmax':>7} | "
        f"{'PDF os %':>8} {'ts s':>7} {'M/Mmax':>7}"
    )
    for run, r in result["runs"].items():
        for i, n in enumerate(names):
            p, f = r["pid"], r["pdf"]
            lines.append(
                f"  {run:<8} {n:<7} {100 * p['overshoot'][i]:8.2f} {p['settling_time_s'][i]:7.3f} "
                f"{p['peak_torque_over_M_max'][i]:7.3f} | {100 * f['overshoot'][i]:8.3f} "
                f"{f['settling_time_s'][i]:7.3f} {f['peak_torque_over_M_max'][i]:7.3f}"
            )
    lines.append("  claims: " + ", ".join(f"{k}={v}" for k, v in result["claims"].items()))
    if "gripper_sinusoid" in result:
        g = result["gripper_sinusoid"]
        lines.append(
            f"  gripper sinusoid (π/12 rad at {g['omega_rad_s']:.3g} rad/s): max |e4| = "
            f"{g['max_abs_error_rad'][3]:.3g} rad, rms {g['rms_error_joint4_rad']:.3g} rad"
        )
    if "coupled_K_I_schedule" in result:
        cs = result["coupled_K_I_schedule"]
        lines.append(f"  coupled K_I schedule (fixed K_I {', '.join(f'{k:.0f}' for k in cs['fixed_K_I'])}):")
        for r in cs["rows"]:
            lines.append(
                f"    step {r['step_rad']:g} rad: K_I* = {', '.join(f'{k:.0f}' for k in r['K_I'])}; "
                "overshoot % "
                f"fixed {', '.join(f'{100 * o:.2f}' for o in r['fixed_K_I_overshoot'])} -> scheduled "
                f"{', '.join(f'{100 * o:.3f}' for o in r['scheduled_overshoot'])}"
            )
    if "passed" in result:
        lines.append(f"  passed: {result['passed']}")
    return "\n".join(lines)


def coupled_K_I_sweep(
    robot: NikolicRobot,
    servos: JointServos,
    q0,
    q1,
    t_final: float,
    joints=None,
    overshoot_tol: float = 1e-3,
    K_hi_factor: float = 1.5,
    rtol: float = 1e-2,
) -> tuple[JointServos, list[dict]]:
    """Raise each joint's K_I in turn to the largest value keeping *every* joint aperiodic and unsaturated.

    Starts from ``servos.K_I`` scaled down by halving until the coupled step is admissible, then one
    Gauss-Seidel sweep; each bisection for joint ``j`` runs on ``[current, K_hi_factor · servos.K_I_j]``,
    so the result is admissible by construction (it depends on the joint order).
    """
    joints = list(range(robot.n_joints) if joints is None else joints)
    start = servos.K_I.copy()
    log = []

    def with_K(K_I):
        return JointServos(**{**servos.__dict__, "K_I": K_I})

    def admissible(s):
        _, m = simulate_step(
            robot, s, q0, q1, t_final, saturate=False, output_dt=t_final / 1500, rtol=1e-6, atol=1e-8
        )
        return bool(np.all(m.overshoot <= overshoot_tol) and np.all(m.peak_torque_ratio <= 1.0))

    scale = 1.0
    while not admissible(with_K(np.where(np.isin(np.arange(len(start)), joints), scale, 1.0) * start)):
        scale *= 0.5
        if scale < 1e-3:
            raise ValueError("no admissible K_I on the coupled robot")
    cur = with_K(np.where(np.isin(np.arange(len(start)), joints), scale, 1.0) * start)
    for j in joints:
        K, limit, n, sec = largest_K_I_coupled(
            robot,
            cur,
            j,
            q0,
            q1,
            t_final,
            overshoot_tol,
            K_hi_factor * start[j],
            rtol,
            all_joints=True,
            K_lo=cur.K_I[j],
        )
        K_I = cur.K_I.copy()
        K_I[j] = K
        cur = with_K(K_I)
        log.append(
            {
                "joint": robot.joint_names[j],
                "K_I": K,
                "limit": limit,
                "simulations": n,
                "seconds": sec,
                "start_scale": scale,
            }
        )
    return cur, log


def coupled_K_I_schedule(
    robot: NikolicRobot,
    servos: JointServos,
    q0,
    steps,
    t_final: float,
    joints=(0, 1, 2),
    overshoot_tol: float = 1e-3,
    rtol: float = 2e-2,
) -> dict:
    """K_I*(θ_d) on the coupled robot: for each step size, the sweep of :func:`coupled_K_I_sweep` from
    ``servos.K_I``; then the fixed ``servos.K_I`` and the scheduled K_I simulated with saturation on."""
    t0 = time.perf_counter()
    q0 = np.asarray(q0, float)
    joints = list(joints)
    rows = []
    for a in steps:
        q1 = q0.copy()
        q1[joints] += a
        _, mf = simulate_step(robot, servos, q0, q1, t_final, output_dt=t_final / 1500, rtol=1e-6, atol=1e-8)
        sched, log = coupled_K_I_sweep(robot, servos, q0, q1, t_final, joints, overshoot_tol, 1.5, rtol)
        _, ms = simulate_step(robot, sched, q0, q1, t_final, output_dt=t_final / 1500, rtol=1e-6, atol=1e-8)
        rows.append(
            {
                "step_rad": float(a),
                "K_I": [float(sched.K_I[j]) for j in joints],
                "limits": [e["limit"] for e in log],
                "fixed_K_I_overshoot": [float(mf.overshoot[j]) for j in joints],
                "scheduled_overshoot": [float(ms.overshoot[j]) for j in joints],
                "fixed_settling_time_s": [float(mf.settling_time[j]) for j in joints],
                "scheduled_settling_time_s": [float(ms.settling_time[j]) for j in joints],
            }
        )
    return {
        "joints": [robot.joint_names[j] for j in joints],
        "fixed_K_I": [float(servos.K_I[j]) for j in joints],
        "rows": rows,
        "wall_time_s": time.perf_counter() - t0,
    }
