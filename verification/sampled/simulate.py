"""One sampled-data run: a LinearPlant with sticking Coulomb friction under a digital controller.

The plant ``dx/dt = A x + B u + sum_i E_i f_i + E_d d`` runs in continuous time; the controller runs
at ``t = kT`` on the sampled (optionally lagged, quantised) output and its command is held (ZOH),
applied after an optional computational delay. Each :class:`servosynth.plants.FrictionElement` gives a
Coulomb torque ``f_i = -level_i sign(v_i)`` while its velocity ``v_i`` is nonzero. At ``v_i = 0``
the element sticks when the torque needed to hold it, ``|lambda_i| <= level_i``; then ``v_i`` is
held at exactly 0 (the dynamics are projected onto the constraint) until ``|lambda_i|`` reaches
``level_i`` (breakaway). Static and kinetic levels are equal (no Stribeck effect).

Gear backlash (:class:`servosynth.plants.linear.GearBacklash`, a dead band of width ``b`` in a shaft
spring) adds a contact mode per element: in contact on either side (the spring torque
``k (delta -+ b/2)``) or apart (no spring torque). Each is affine too, and the switches
(``delta`` reaching ``+-b/2``) are events of the same kind as a friction element's velocity
reaching zero. The spring torque is continuous across a switch, so a switch changes no state.

Within a sample interval each friction mode (stuck / sliding + / sliding - per element) has affine
dynamics, so two integration strategies are offered:

* :class:`Exact` (default): the augmented state ``[x, u, d, d', 1]`` evolves by ``exp(M_mode t)``,
  exact for constant or piecewise-affine disturbances. Exponentials are cached per (mode,
  substep length); events (velocity zero crossing, breakaway) are found by root-finding on the
  Taylor series of the same exact solution, summed to machine precision over one substep.
* :class:`Stiff`: scipy ``solve_ivp`` (Radau by default) with terminal events, for any
  disturbance ``d(t)``; also the tight-tolerance reference in the tests.
"""

from __future__ import annotations

import time

import numpy as np

from servosynth.plants.linear import LinearPlant, as_plant
from servosynth.verification.sampled.chain import SCALAR, Pipe, Start
from servosynth.verification.sampled.hybrid import hybrid_for
from servosynth.verification.sampled.options import LoopOptions
from servosynth.verification.sampled.pwm import Coast
from servosynth.verification.sampled.run import Disturbance, Run
from servosynth.verification.sampled.solution import SimulationStats, Solution
from servosynth.verification.sampled.strategies import Exact, Stiff


def simulate(
    plant: LinearPlant,
    controller,
    reference,
    t_final: float,
    *,
    loop: LoopOptions | None = None,
    x0=None,
    solver=None,
    output_dt: float | None = None,
) -> Solution:
    """Simulate the sampled-data loop: continuous plant with sticking friction, digital controller.

    Parameters
    ----------
    plant : LinearPlant or control.StateSpace
        SISO plant ``y = C x``; its ``friction`` elements act unless ``loop.friction`` is False.
    controller
        Object with ``T`` (s), ``initial_state(y0)`` and ``step(state, y, r) -> (u, next_state)``.
        It runs at ``t = kT`` on the measured ``y(kT)`` and ``r(kT)``.
    reference : callable
        ``r(t)``, e.g. a :mod:`servosynth.verification.references` object.
    t_final : float
        End time, s; rounded down to a whole number of samples.
    loop : LoopOptions, optional
        The measurement and command chain, the disturbance and whether friction acts (default: none of
        the chain, no disturbance, friction on).
    x0 : array, optional
        Initial plant state (zeros by default). A zero velocity starts stuck if it can.
    solver : Exact or Stiff, optional
        Integration strategy (default :class:`Exact`, or :class:`Stiff` for a general disturbance).
    output_dt : float, optional
        If given, ``Solution.t`` is ``arange(0, K T, output_dt)`` with the exact intersample state.

    Returns
    -------
    Solution
    """
    wall0 = time.perf_counter()
    plant = as_plant(plant)
    loop = loop or LoopOptions()
    sensor_lag = loop.sensor_lag
    T = float(controller.T)
    d_cmp = float(loop.computational_delay)
    if not 0.0 <= d_cmp < T:
        raise ValueError("computational_delay must lie in [0, T)")
    disturbance = Disturbance.of(loop.disturbance)
    if solver is None:
        solver = Exact() if disturbance.affine is not None else Stiff()
    solver.check(disturbance)
    hyb = hybrid_for(plant, loop.friction, sensor_lag, solver.max_substep)
    coast = Coast(hyb, plant, loop, solver.max_substep) if loop.pwm_coast else None
    n_expm0 = hyb.n_expm
    K = int(np.floor(t_final / T + 1e-9))
    run = Run(hyb, disturbance, record=output_dt is not None, t_end=K * T)
    n, N = hyb.n, hyb.N

    z = np.zeros(N)
    if x0 is not None:
        z[:n] = np.asarray(x0, float).ravel()
    if sensor_lag:
        z[n] = hyb.C @ z[:n]
    z[hyb.i1] = 1.0
    z[hyb.iD], z[hyb.id1] = disturbance.at(0.0)
    key0 = hyb.resolve(z)
    run.log(tuple(1 for _ in key0), key0, 0.0)  # counts the elements stuck at the start
    run.events.clear()
    run.n_events = 0
    run.n_contact = 0
    mode = hyb.mode(key0)
    z[mode.stuck_vidx] = 0.0

    # intervals in one sample: [0, d) with the old command, [d, T) with the new one
    offsets = [0.0, d_cmp] if d_cmp > 0 else [0.0]
    lengths = [d_cmp, T - d_cmp] if d_cmp > 0 else [T]

    Cz = np.concatenate([hyb.C, np.zeros(N - n)])
    ts = np.arange(K + 1) * T
    xs = np.empty((K + 1, n))
    ymeas = np.empty(K + 1)
    ucmd = np.empty(K + 1)
    uapp = np.empty(K + 1)
    rs = np.asarray(reference(ts), float) * np.ones(K + 1)
    stuck_s = np.zeros((K + 1, len(hyb.elements)), bool)
    r_list = rs.tolist()  # plain floats for the controller's arithmetic (same bits, less overhead)
    cstate = None
    u_prev = 0.0
    # the chain at rest at 0 before the first sample
    start = Start(K + 1, None, 0.0, T)
    measure = Pipe(loop, ("sample",), SCALAR, start)
    command = Pipe(loop, ("command", "amplifier"), SCALAR, start)
    measured, commanded = bool(measure), bool(command)
    interval = solver.interval

    for k in range(K + 1):
        tk = k * T
        xs[k] = z[:n]
        stuck_s[k] = mode.stuck_mask
        ym = z[n] if sensor_lag else float(Cz @ z)
        if measured:
            ym = float(measure(ym, k))
        ymeas[k] = ym
        if cstate is None:
            cstate = controller.initial_state(ym)
        u, cstate = controller.step(cstate, ym, r_list[k])
        ucmd[k] = u
        if commanded:
            u = command(u, k)
        uapp[k] = u
        if k == K:
            break
        for off, L in zip(offsets, lengths, strict=True):
            z[hyb.iu] = u_prev if (off == 0.0 and d_cmp > 0) else u
            if coast is not None:
                h = coast.hybrid(z[hyb.iu])
                if h is not run.h:
                    run.h, mode = h, h.mode(mode.key)
            z, mode = interval(run, z, mode, tk + off, L)
        u_prev = u

    if output_dt is None:
        t_out, x_out, u_out, r_out, stuck_out = ts, xs, uapp, rs, stuck_s
    else:
        t_out = np.arange(0.0, K * T + 1e-9 * T, output_dt)
        starts = np.array([p[0] for p in run.pieces])
        idx = np.searchsorted(starts, t_out, side="right") - 1
        x_out = np.empty((t_out.size, n))
        u_out = np.empty(t_out.size)
        stuck_out = np.zeros((t_out.size, len(hyb.elements)), bool)
        cache: dict = {}
        for j, (tt, ip) in enumerate(zip(t_out, idx, strict=True)):
            piece = run.pieces[max(ip, 0)]
            zt = solver.state_at(run, piece, tt, cache)
            x_out[j] = zt[:n]
            u_out[j] = piece[1][hyb.iu]
            stuck_out[j] = [s == 0 for s in piece[2][: hyb.nf]]
        r_out = np.asarray(reference(t_out), float) * np.ones(t_out.size)

    n_sub = solver.substeps(hyb, hyb.mode(key0), lengths[-1])
    stats = SimulationStats(
        solver=solver.name,
        n_samples=K + 1,
        n_friction_events=run.n_events,
        n_stick_intervals=run.n_stick,
        n_matrix_exponentials=hyb.n_expm - n_expm0 + (coast.n_expm() if coast else 0),
        substeps_per_interval=n_sub,
        wall_time_s=time.perf_counter() - wall0,
        n_contact_events=run.n_contact,
    )
    return Solution(
        t=t_out,
        x=x_out,
        y=x_out @ hyb.C,
        u=u_out,
        r=r_out,
        sample_times=ts,
        stats=stats,
        u_command=ucmd,
        y_measured=ymeas,
        stuck=stuck_out,
        events=tuple(run.events),
        friction_names=tuple(e.name for e in hyb.elements),
        state_names=tuple(plant.state_names),
        T=T,
        computational_delay=d_cmp,
    )
