"""The robot simulation driver: break times, the friction-mode decisions at events, one strategy's pieces."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from servosynth.verification.robot.cvodes_backend import Cvodes
from servosynth.verification.robot.loop import STUCK, ClosedLoop, coulomb_levels, velocity_mode
from servosynth.verification.robot.realisation import block_bank
from servosynth.verification.robot.scipy_backend import ScipyImplicit
from servosynth.verification.robot.solution import RobotSolution
from servosynth.verification.robot.strategy import Integration, Strategy

__all__ = ["simulate_robot"]


def simulate_robot(
    robot,
    controller,
    reference,
    t_final: float,
    *,
    actuator=None,
    position_sensor=None,
    velocity_sensor=None,
    torque_limit=None,
    computational_delay: float = 0.0,
    q0=None,
    qd0=None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    output_dt: float | None = None,
    friction: bool = True,
    parasitic_scale: float = 1.0,
    disturbance: Callable[[float], np.ndarray] | None = None,
    robot_schedule: Sequence[tuple[float, object]] = (),
    q_bound: float = 1e3,
    qd_bound: float = 1e4,
    error_bound: float | None = None,
    solver: Strategy | None = None,
    method: str | None = None,
    max_step: float = np.inf,
    max_events: int = 100_000,
) -> RobotSolution:
    """Simulate a robot in closed loop with a continuous or sampled controller.

    Parameters
    ----------
    robot : object
        ``n_joints``, ``mass_matrix(q)`` (SPD, N·m·s²/rad), ``bias_torque(q, qd)`` (Coriolis/centrifugal
        + gravity + viscous, N·m), ``coulomb`` (Coulomb level per joint, N·m); the dynamics are
        ``M(q) qdd = tau - bias(q, qd) - f_coulomb``.
    controller : object
        Continuous: ``n_states``, ``derivative(t, xc, q_meas, qd_meas, ref) -> (n_states,)``,
        ``output(t, xc, q_meas, qd_meas, ref) -> (n,)``, where ``ref = (q_d, qd_d, qdd_d)``; its
        state starts at ``controller.initial_state()`` if it has one, else zeros.
        Sampled (has ``T``, s): ``initial_state()``, ``step(state, q_meas, qd_meas, ref_k) -> (u,
        next_state)``; the sample at ``kT`` is applied from ``kT + computational_delay`` with ZOH
        (zero command before the first application).
    reference : Reference
        Desired joint motion (:mod:`servosynth.verification.references`) with one value per joint (or
        a scalar reference on a one-joint robot): ``derivatives(t) -> (q_d, qd_d, qdd_d)`` in rad,
        rad/s, rad/s². The simulator restarts at its ``breakpoints``; :class:`Cvodes` traces it when
        it is ``traceable``.
    t_final : float
        End time, s.
    actuator, position_sensor, velocity_sensor : list, optional
        One SISO block per joint (see :func:`siso_state_space`; ``None`` entries are unit gains):
        command -> torque, q_i -> measured q_i, qd_i -> measured qd_i. States start in steady state
        (sensors at ``q0``, ``qd0``; actuators at the initial command).
    torque_limit : float or (n,) array, optional
        ``|tau_i|`` saturation after the actuator, N·m.
    computational_delay : float
        Sampled controllers only, in ``[0, T)``, s.
    q0, qd0 : (n,) arrays
        Initial joint state (default: ``reference(0)`` and zeros).
    rtol, atol : float
        Solver tolerances (``atol`` on every state; parasitic states are scaled to O(their input)).
        :class:`Cvodes` passes them times its ``tolerance_factor``: at equal nominal tolerances CVODES's
        errors are far above Radau IIA's.
    output_dt : float, optional
        Uniform output grid (dense output); default: the solver's own steps (CVODES: its scan points).
    friction : bool
        ``False`` drops the Coulomb friction (viscous stays in ``bias_torque``).
    parasitic_scale : float
        Multiplies every parasitic time constant (mu / 7.55e-4 for the SCARA).
    disturbance : callable, optional
        ``t -> (n,)`` torque added to the joint torque, N·m.
    robot_schedule : sequence of (t_switch, robot)
        From ``t_switch`` on, use ``robot`` (e.g. a payload picked up); ``q``, ``qd`` continuous.
    q_bound, qd_bound, error_bound : float
        Divergence: stop with ``stats["diverged"] = True`` at the first time ``max|q| = q_bound``
        (rad), ``max|qd| = qd_bound`` (rad/s) or, if given, ``max|q_d - q| = error_bound`` (rad),
        located by event root-finding; solver failure also counts as divergence.
    solver : Cvodes or ScipyImplicit, optional
        Integration strategy (any object with the ``init`` of
        :class:`~servosynth.verification.robot.strategy.Strategy`). Default: :class:`Cvodes` when
        the whole loop traces symbolically (robot, controller, reference, disturbance;
        ``stats["symbolic"]``), else ``ScipyImplicit("Radau")`` (``stats["solver_choice"]`` says why).
    method : {"Radau", "BDF"}, optional
        Shorthand for ``solver=ScipyImplicit(method)``. Radau restarts better (BDF drops to order 1 at
        every restart).
    max_step : float
        Largest solver step, s (scipy strategies).
    max_events : int
        Stop (``success=False``) after this many friction mode switches (chattering guard).

    Returns
    -------
    RobotSolution
    """
    wall0 = time.perf_counter()
    if method is not None:
        if solver is not None:
            raise ValueError("give either solver= or method=, not both")
        solver = ScipyImplicit(method)
    if solver is not None and not callable(getattr(solver, "init", None)):
        raise TypeError("solver must be an integration strategy: Cvodes() or ScipyImplicit(...)")
    n = int(robot.n_joints)
    shape = getattr(reference, "shape", None)
    if shape is not None and tuple(shape) != (n,) and not (tuple(shape) == () and n == 1):
        raise ValueError(f"a reference of shape {tuple(shape)} on {n} joints: give one value per joint")
    schedule = sorted(((float(ts), r) for ts, r in robot_schedule), key=lambda x: x[0])
    for _, r in schedule:
        if int(r.n_joints) != n:
            raise ValueError("robot_schedule robots must have the same number of joints")
    if hasattr(controller, "T"):
        if not 0.0 <= computational_delay < float(controller.T):
            raise ValueError("computational_delay must be in [0, T)")
    elif computational_delay != 0.0:
        raise ValueError("computational_delay needs a sampled controller (one with T)")

    banks = (block_bank(b, n, parasitic_scale) for b in (actuator, position_sensor, velocity_sensor))
    levels = coulomb_levels(robot, n, friction)
    loop = ClosedLoop(robot, controller, reference, *banks, torque_limit, disturbance, levels)
    y, xk = _initial_state(loop, q0, qd0)
    marks = _break_times(loop, t_final, computational_delay, schedule)
    for ts, r in schedule:
        if ts <= 0:
            loop.set_robot(r, coulomb_levels(r, n, friction))

    grid = None if output_dt is None else np.arange(0.0, t_final + 0.5 * output_dt, output_dt)
    options = dict(
        rtol=rtol, atol=atol, max_step=max_step, bounds=(q_bound, qd_bound, error_bound), grid=grid
    )
    run, choice = _start(solver, loop, y, options)
    marks += [(b, "ref") for b in run.restart_times(t_final)]
    marks = sorted(set(marks), key=lambda m: (m[0], _MARK_ORDER[m[1]]))

    driver = _Driver(loop, run, choice, xk, schedule, friction, computational_delay, max_events)
    driver.simulate(y, marks)
    rec_t, rec_y, sig, extra = run.result()
    stats = driver.stats
    stats.update(extra)
    stats["wall_time_s"] = time.perf_counter() - wall0
    ys = np.array(rec_y)
    return RobotSolution(
        t=np.array(rec_t),
        q=ys[:, :n],
        qd=ys[:, n : 2 * n],
        tau=np.array(sig[1]),
        u=np.array(sig[0]),
        q_meas=np.array(sig[2]),
        qd_meas=np.array(sig[3]),
        ref=np.array(sig[4]),
        ref_qd=np.array(sig[5]),
        friction=np.array(sig[6]),
        stuck=np.array(sig[7]),
        stats=stats,
    )


# order of break times at the same instant: a delayed application or a switch before the sample
_MARK_ORDER = {"sample": 1, "apply": 0, "robot": 0, "ref": 0, "end": 2}


def _initial_state(loop: ClosedLoop, q0, qd0) -> tuple[np.ndarray, object]:
    """The initial state ``y`` (blocks in steady state) and a sampled controller's initial state."""
    n, ctrl = loop.n, loop.ctrl
    ref0 = loop.desired(0.0)
    q = np.asarray(ref0[0] if q0 is None else q0, float).reshape(n).copy()
    qd = np.zeros(n) if qd0 is None else np.asarray(qd0, float).reshape(n).copy()
    y = np.zeros(loop.N)
    y[:n], y[n : 2 * n] = q, qd
    y[loop.sp] = loop.psen.steady_state(q)
    y[loop.sv] = loop.vsen.steady_state(qd)
    xk = None
    if loop.sampled:
        xk = ctrl.initial_state()
    elif loop.nc:
        init = getattr(ctrl, "initial_state", None)
        y[loop.sc] = np.asarray(init(), float) if init else 0.0
    if not loop.sampled:
        qm, qdm = loop.measure(y)
        y[loop.sa] = loop.act.steady_state(loop.command(0.0, y, qm, qdm, ref0))
    return y, xk


def _break_times(loop: ClosedLoop, t_final: float, delay: float, schedule) -> list[tuple[float, str]]:
    """Where the integration restarts, with why: samples and delayed applications (sampled), reference
    kinks (continuous), robot switches, the end."""
    marks: list[tuple[float, str]] = [(t_final, "end")]
    if loop.sampled:
        T = float(loop.ctrl.T)
        k_last = int(np.floor(t_final / T + 1e-9))
        for k in range(k_last + 1):
            marks.append((k * T, "sample"))
            if delay > 0 and k * T + delay < t_final:
                marks.append((k * T + delay, "apply"))
    else:
        marks += [(float(b), "ref") for b in getattr(loop.ref, "breakpoints", ()) if 0 < b < t_final]
    marks += [(ts, "robot") for ts, _ in schedule if 0 < ts < t_final]
    return marks


def _start(solver, loop: ClosedLoop, y: np.ndarray, options: dict) -> tuple[Integration, str]:
    """The run of ``solver``; without one, CVODES where the whole loop traces, else scipy's Radau."""
    if solver is not None:
        return solver.init(loop, **options), "given"
    cvodes = Cvodes().init(loop, **options)
    untraced = cvodes.untraced(y)
    if not untraced:
        return cvodes, "default"
    choice = f"default: scipy Radau ({', '.join(untraced)} not traceable)"
    return ScipyImplicit("Radau").init(loop, **options), choice


class _Driver:
    """The hybrid logic of one run between the strategy's pieces: friction-mode decisions at events,
    ZOH updates, delayed applications and robot switches at break times, the statistics and the stop
    conditions."""

    def __init__(
        self, loop: ClosedLoop, run: Integration, choice: str, xk, schedule, friction, delay, max_events
    ):
        self.loop, self.run, self.xk = loop, run, xk
        self.schedule, self.friction, self.delay, self.max_events = schedule, friction, delay, max_events
        self.n = loop.n
        self.stats = dict(
            solver=run.strategy.name,
            solver_choice=choice,
            method_note=run.strategy.method_note,
            success=True,
            message="completed",
            diverged=False,
            t_diverged=None,
            diverged_reason=None,
            n_events=0,
            n_stick_intervals=0,
            n_segments=0,
            nfev=0,
            njev=0,
            nlu=0,
        )
        self.t = 0.0
        self.done = False  # stopped before t_final
        self.pending = None  # a sample waiting for its delayed application
        self.after_mark = False  # the last restart was a break time (not an event)
        self.jumped = False  # the command or reference jumped at the last break time
        self.zero_length = 0  # pieces in a row that made no progress

    def set_mode(self, new_mode, y) -> None:
        """Enter ``new_mode``; joints that stick get exactly zero velocity."""
        loop = self.loop
        old_stuck = (loop.mode == STUCK) & loop.has_friction
        new_stuck = (new_mode == STUCK) & loop.has_friction
        self.stats["n_stick_intervals"] += int(np.sum(new_stuck & ~old_stuck))
        loop.mode = new_mode
        y[self.n : 2 * self.n][new_stuck] = 0.0

    def recheck(self, t, y, zero_vel, breaking) -> bool:
        """New friction mode after an event or a jump of the torque; False when none is consistent."""
        new_mode = self.loop.decide_mode(t, y, zero_vel, breaking)
        if new_mode is None:
            self.stats.update(success=False, message=f"no consistent friction mode at t={t:.9g}")
            return False
        if not np.array_equal(new_mode, self.loop.mode):
            self.stats["n_events"] += 1
            self.set_mode(new_mode, y)
        return True

    def simulate(self, y: np.ndarray, marks) -> None:
        """Run from ``t = 0`` through the sorted break times ``marks``."""
        loop, n = self.loop, self.n
        loop.mode = velocity_mode(y[n : 2 * n])
        ok = self.recheck(0.0, y, (y[n : 2 * n] == 0.0) & loop.has_friction, {})
        self.stats["n_events"] = 0
        self.done = not ok
        self.run.at_restart(0.0, y)
        for t_mark, kind in marks:
            loop.t_cap = np.nextafter(t_mark, -np.inf) if kind == "ref" else np.inf
            y = self.advance(t_mark, y)
            if self.done:
                break
            self.t = t_mark
            loop.t_cap = np.inf
            if kind == "end" or not self.restart(t_mark, kind, y):
                break
        self.run.at_end(self.t, y, self.done)

    def advance(self, t_mark: float, y: np.ndarray) -> np.ndarray:
        """Integrate piece by piece to ``t_mark``, deciding the friction mode at every event."""
        loop, n, stats = self.loop, self.n, self.stats
        while self.t < t_mark and not self.done:
            evs = loop.events()
            piece = self.run.integrate_piece(
                self.t, t_mark, y, evs, after_mark=self.after_mark, command_jumped=self.jumped
            )
            self.jumped = False
            stats["n_segments"] += 1
            for key, c in zip(("nfev", "njev", "nlu"), piece.counts, strict=True):
                stats[key] += int(c)
            y = piece.y
            if piece.status.startswith("failed"):
                stats.update(success=False, message=f"solver {piece.status}", diverged=True)
                stats.update(t_diverged=piece.t_end, diverged_reason="solver failure")
                self.done = True
            elif piece.diverged:
                stats.update(diverged=True, t_diverged=piece.t_end, message="diverged: bound reached")
                stats["diverged_reason"] = "bound on |q|, |qd| or tracking error reached"
                self.done = True
            self.zero_length = self.zero_length + 1 if piece.t_end <= self.t else 0
            self.t = piece.t_end
            if self.done or piece.status == "finished":
                break
            if self.zero_length > 50:
                stats.update(
                    success=False, message=f"friction mode switches without progress at t={self.t:.9g}"
                )
                self.done = True
                break
            self.after_mark = False
            zero_vel = (loop.mode == STUCK) & loop.has_friction
            breaking = {}
            for i in piece.fired:
                e = evs[i]
                if e.kind == "zero_velocity":
                    y[n + e.joint] = 0.0
                    zero_vel[e.joint] = True
                else:
                    breaking[e.joint] = e.sign
            n_before = stats["n_events"]
            if not self.recheck(self.t, y, zero_vel, breaking):
                self.done = True
                break
            stats["n_events"] = n_before + 1
            self.run.at_restart(self.t, y)
            if stats["n_events"] >= self.max_events:
                stats.update(
                    success=False, message=f"stopped after max_events={self.max_events} mode switches"
                )
                self.done = True
        return y

    def restart(self, t_mark: float, kind: str, y: np.ndarray) -> bool:
        """Apply the break time ``(t_mark, kind)`` to the loop; False when no friction mode is consistent
        after it (the run stops)."""
        loop, n = self.loop, self.n
        if kind == "robot":
            for ts, r in self.schedule:
                if ts == t_mark:
                    loop.set_robot(r, coulomb_levels(r, n, self.friction))
            stuck_now = (loop.mode == STUCK) & loop.has_friction
            loop.mode = np.where(stuck_now, STUCK, velocity_mode(y[n : 2 * n]))
        elif kind == "sample":
            qm, qdm = loop.measure(y)
            u_k, self.xk = loop.ctrl.step(self.xk, qm.copy(), qdm.copy(), loop.desired(t_mark))
            u_k = np.asarray(u_k, float).reshape(n).copy()
            if self.delay == 0.0:
                loop.u_hold = u_k
            else:
                self.pending = u_k
        elif kind == "apply" and self.pending is not None:
            loop.u_hold = self.pending
        self.jumped = kind in ("sample", "apply", "ref")
        # a jump of the torque can break a stuck joint away at once (its event would start positive)
        zero_vel = ((loop.mode == STUCK) | (y[n : 2 * n] == 0.0)) & loop.has_friction
        if zero_vel.any() and not self.recheck(t_mark, y, zero_vel, {}):
            return False
        self.run.at_restart(t_mark, y)
        self.after_mark = True
        return True
