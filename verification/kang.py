"""Verification of the Kang-Horowitz-Leitmann SCARA design: pick-and-place simulation, μ* by simulation
(bisection of the parasitic time-constant scale), linear μ* over frozen configurations, digital version.

Instability criterion of the μ* bisection (a run at parasitic scale k, i.e. μ = k·7.55e-4 s):
*unstable* when the simulator's divergence event fires (``|θd − θ| = error_bound`` rad on some joint,
or the solver fails) or when, during the final dwell of the task (reference at rest for
``settle_window`` s), the rms joint velocity exceeds ``v_osc`` rad/s. A stable loop comes to rest
there (the Coulomb friction sticks both joints, velocities are exactly 0), an unstable one sustains or
grows an oscillation whose amplitude the saturating nonlinear term ρ K̄z/(||K̄z||+ε) limits.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from servosynth.plants.kang_scara import MU_PAPER, KangScara
from servosynth.synthesis.robust_deterministic import (
    RobustDeterministicDesign,
    continuous_controller,
    frozen_forms,
    linear_mu_star,
    sampled_controller,
    sampled_spectral_radius,
)
from servosynth.verification.references import Waypoints
from servosynth.verification.robot import RobotSolution, simulate_robot


@dataclass(frozen=True)
class PickAndPlace:
    """Rest-to-rest 7th-order moves ``waypoints`` (rad) in ``durations`` (s); payload picked at ``t_pick``.

    The paper's Fig. 4 (trajectory, payload changes) is missing from our copy; this task has the same
    form (7th-order polynomial for both axes, a pick and a place).
    """

    waypoints: tuple
    durations: tuple
    t_pick: float | None = None
    t_place: float | None = None

    @property
    def t_final(self) -> float:
        return float(sum(self.durations))

    def reference(self) -> Waypoints:
        """The task as joint reference: 7th-order moves through the waypoints."""
        return Waypoints(self.waypoints, self.durations)

    def peak_velocity(self) -> float:
        # 7th-order rest-to-rest: peak velocity 35/16 · Δ / duration
        w = np.asarray(self.waypoints, float)
        return float(max(np.max(np.abs(w[i + 1] - w[i])) * 35 / 16 / d for i, d in enumerate(self.durations)))


@dataclass(frozen=True)
class _Traceable:
    """The continuous law (3.8)-(3.11) with its prefilters, written so that the
    :class:`~servosynth.verification.robot.Cvodes` strategy can trace it: no float casts of the
    reference, a norm whose derivative exists at z = 0. Same numbers as ``continuous_controller``."""

    law: object
    prefilter: tuple
    x0: np.ndarray

    @property
    def n_states(self) -> int:
        return self.prefilter[0].shape[0]

    def initial_state(self) -> np.ndarray:
        return self.x0.copy()

    def derivative(self, t, xc, q_meas, qd_meas, ref):
        A, B, _, _ = self.prefilter
        return A @ xc + B @ np.concatenate([ref[0], ref[1]])

    def output(self, t, xc, q_meas, qd_meas, ref):
        _, _, C, D = self.prefilter
        law = self.law
        w = law.Kbar @ (C @ xc + D @ np.concatenate([ref[0], ref[1]]) - np.concatenate([q_meas, qd_meas]))
        # eq (3.11); sqrt(w·w + 1e-300) is ||w|| in floats and keeps the AD Jacobian finite at w = 0
        return -law.gamma1 * w - law.rho * w / (np.sqrt(w @ w + 1e-300) + law.epsilon)


def _blocks(robot: KangScara):
    par = robot.parasitics
    return {
        "actuator": [g.zpk() for g in par.actuator],
        "position_sensor": [g.zpk() for g in par.position_sensor],
        "velocity_sensor": [g.zpk() for g in par.velocity_sensor],
    }


def simulate_task(
    robot: KangScara,
    design: RobustDeterministicDesign,
    task: PickAndPlace,
    *,
    scale: float = 1.0,
    payload: float = 0.0,
    sample_time: float | None = None,
    computational_delay: float = 0.0,
    error_bound: float = 0.5,
    rtol: float = 1e-6,
    atol: float = 1e-8,
    max_events: int = 3000,
) -> RobotSolution:
    """The task in closed loop (continuous law, or sampled with ``sample_time`` and delay).

    ``payload`` (kg) is held between ``task.t_pick`` and ``task.t_place`` (the whole run if no t_pick).
    """
    ref = task.reference()
    ref0 = ref.derivatives(0.0)
    r0 = (tuple(ref0[0]), tuple(ref0[1]))
    if sample_time is None:
        c = continuous_controller(robot, design.law, r0)
        ctrl = _Traceable(c.law, c.prefilter, c.initial_state())
    else:
        ctrl = sampled_controller(robot, design.law, sample_time, r0)
    empty = robot.with_payload(0.0)
    schedule = []
    start = empty
    if payload > 0:
        loaded = robot.with_payload(payload)
        if task.t_pick is None:
            start = loaded
        else:
            schedule.append((task.t_pick, loaded))
            if task.t_place is not None:
                schedule.append((task.t_place, empty))
    return simulate_robot(
        start,
        ctrl,
        ref,
        task.t_final,
        **_blocks(robot),
        computational_delay=computational_delay,
        parasitic_scale=scale,
        robot_schedule=schedule,
        error_bound=error_bound,
        rtol=rtol,
        atol=atol,
        max_events=max_events,
    )


def instability(sol: RobotSolution, task: PickAndPlace, settle_window: float = 0.4, v_osc: float = 0.05):
    """``(unstable, reason)`` by the module's criterion."""
    if sol.diverged:
        return True, f"diverged at t={sol.t_diverged:.3g} s ({sol.stats.get('diverged_reason')})"
    if not sol.stats.get("success", True):
        return True, sol.stats.get("message", "solver stopped")
    late = sol.t >= task.t_final - settle_window
    rms = np.sqrt(np.mean(sol.qd[late] ** 2, axis=0))
    if np.max(rms) > v_osc:
        return True, f"sustained oscillation in the final dwell: rms joint velocity {np.max(rms):.3g} rad/s"
    return False, f"at rest in the final dwell (rms joint velocity {np.max(rms):.2g} rad/s)"


@dataclass(frozen=True)
class MuStarSimulation:
    """Bracket of μ*/7.55e-4 from simulation: ``stable_at`` < μ*/μ < ``unstable_at``."""

    stable_at: float
    unstable_at: float
    runs: tuple  # (scale, unstable, reason, wall_s)
    wall_time_s: float

    @property
    def mu_bracket(self) -> tuple[float, float]:
        return self.stable_at * MU_PAPER, self.unstable_at * MU_PAPER


def mu_star_simulation(
    robot: KangScara, design, task: PickAndPlace, lo: float = 2.0, hi: float = 8.0, steps: int = 3, **kw
) -> MuStarSimulation:
    """Bisect (geometrically) the parasitic scale between a stable ``lo`` and an unstable ``hi``."""
    t0 = time.perf_counter()
    runs = []

    def unstable(k):
        t1 = time.perf_counter()
        sol = simulate_task(robot, design, task, scale=k, **kw)
        bad, why = instability(sol, task)
        runs.append((float(k), bad, why, time.perf_counter() - t1))
        return bad

    for _ in range(4):  # widen the bracket if the guesses were wrong (bounded)
        if unstable(lo):
            hi, lo = lo, lo / 2
            continue
        break
    for _ in range(4):
        if any(k == hi and b for k, b, *_ in runs) or unstable(hi):
            break
        lo, hi = hi, hi * 2
    for _ in range(steps):
        mid = float(np.sqrt(lo * hi))
        if unstable(mid):
            hi = mid
        else:
            lo = mid
    return MuStarSimulation(lo, hi, tuple(runs), time.perf_counter() - t0)


def linear_mu_star_grid(robot: KangScara, design, gain: float, theta2_grid, payload_grid) -> dict:
    """Exact μ* of the linear loop (gain·K̄) at frozen (θ2, payload): per point and the minimum, in s."""
    t0 = time.perf_counter()
    pts = [
        (t2, m, linear_mu_star(s, design.Kbar, gain))
        for t2, m, s in frozen_forms(robot, theta2_grid, payload_grid)
    ]
    worst = min(pts, key=lambda x: x[2])
    return {
        "min": float(worst[2]),
        "at": {"theta2": worst[0], "payload": worst[1]},
        "points": [{"theta2": a, "payload": b, "mu_star": float(c)} for a, b, c in pts],
        "wall_time_s": time.perf_counter() - t0,
    }


def digital_study(robot: KangScara, design, T: float, delay: float, theta2_grid, payload_grid) -> dict:
    """Worst spectral radius of the sampled linear loop over frozen configurations, with and without delay.

    Reported for the law's linear part (γ1) and for its linearisation at z = 0 (γ1 + ρ/ε).
    """
    t0 = time.perf_counter()
    forms = frozen_forms(robot, theta2_grid, payload_grid)
    out = {}
    for name, g in (("linear_part", design.gamma1), ("linearised", design.linearised_gain)):
        for dname, dl in (("no_delay", 0.0), ("delay", delay)):
            out[f"{name}_{dname}"] = max(sampled_spectral_radius(s, design.Kbar, g, T, dl) for *_, s in forms)
    out["wall_time_s"] = time.perf_counter() - t0
    return out
