"""Speed and accuracy of the sampled-data friction simulator against python-control, and a
1000-run Monte-Carlo over load inertia and friction levels.

Kim flexible joint, paper gains L1 (eq (11)), 0.2 V step, Coulomb friction on. The tight reference
is our event-located solve_ivp strategy (DOP853, rtol 1e-11, atol 1e-14). python-control is used
as its users would: ``control.nlsys`` plant with ``-F sign(v)`` friction (it cannot stick) and
the digital controller in a sample loop over ``input_output_response`` with ``max_step`` 1 ms.
That loop is slow (minutes for 30 s), so it runs over the first ``pc_horizon`` seconds, which hold
the breakaway/stick transient; our simulator is timed over the same horizon for the ratio, and over
30 s on its own; single-run times are median CPU seconds (``process_time``), on a new plant object
each time (a repeat on the same plant reuses its friction modes and is reported beside it).
``monte_carlo_1000_s`` is wall time on the 2 worker processes of the shared local pool
(:func:`servosynth.verification.parallel.local_pool`, started and warmed before the clock starts).
``monte_carlo_cpu_s`` is the workers' CPU time for the same runs (``monte_carlo_cpu_per_run_ms`` per run),
the figure to read on a shared machine, where the wall time also counts other processes' turns.
Last printed line: JSON with ``ratio_vs_python_control``, ``monte_carlo_1000_s`` and ``max_abs_error``
(ours vs the reference over 30 s, volts).

The Monte-Carlo runs one chunk of samples per worker in lockstep
(:func:`servosynth.verification.sampled.simulate_batch`: all runs advance together; the friction events
of all runs in a sample are located together, on the same exact solution as the scalar code), then tests
all runs for a limit cycle at once (:func:`servosynth.verification.checks.detect_limit_cycles`). One chunk
per worker: a lockstep sample costs about the same for 100 runs as for 500 (numpy call overheads), so
fewer, larger batches are faster. The physical limit is about 600 samples x a 4x4 update per run
(19 Mflop for 1000 runs, ~0.01 s); what the runs cost beyond it is numpy call overhead: the event search
of a sample in which some run has an event is a few hundred calls (about 2 ms per worker, whatever the batch
size; about half of the 600 samples have one), and the per-plant mode setup (0.2 ms per run).

Run: ``python -m benchmarks.bench_simulation`` (about 20-40 s on 2 cores).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import yaml

from servosynth.plants import kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.verification.checks import detect_limit_cycles
from servosynth.verification.parallel import local_pool
from servosynth.verification.references import Step
from servosynth.verification.sampled import Stiff, simulate, simulate_batch

T = 0.05
# eq (11), read from the example where the paper's numbers live
_EXAMPLE = yaml.safe_load((Path(__file__).parents[1] / "examples" / "kim_flexible_joint.yaml").read_text())
L1 = [_EXAMPLE["paper"]["gains"][f"K{i}"] for i in range(1, 7)]
STEP = 0.2


def _controller():
    return DelayedOutputController(DelayedOutputStructure(T, h=2, n_delays=3, n_integrators=2), L1)


def _best_time(fn, repeat):
    """Median CPU seconds (``process_time``: the machine may be shared) of ``repeat`` calls."""
    ts = []
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        ts.append(time.process_time() - t0)
    return float(np.median(ts)), out


def python_control_loop(plant, ctrl, t_final, smooth_eps=None, method="RK45", max_step=1e-3):
    """The Kim loop as a python-control user writes it: nlsys plant + digital controller loop."""
    import control as ct

    A, B = plant.A, plant.B[:, 0]
    fr = plant.friction
    sgn = np.sign if smooth_eps is None else (lambda v: np.tanh(v / smooth_eps))

    def upd(t, x, u, params):
        dx = A @ x + B * u[0]
        for e in fr:
            dx = dx - e.column * e.level * sgn(x[e.velocity_index])
        return dx

    sys = ct.nlsys(upd, lambda t, x, u, params: x[:1], inputs=1, outputs=1, states=4, name="kim")
    K = int(round(t_final / T))
    x = np.zeros(4)
    st = ctrl.initial_state(0.0)
    ys = np.empty(K + 1)
    for k in range(K + 1):
        ys[k] = x[0]
        u, st = ctrl.step(st, x[0], STEP)
        if k == K:
            break
        resp = ct.input_output_response(
            sys, [k * T, (k + 1) * T], u, x, solve_ivp_method=method, solve_ivp_kwargs={"max_step": max_step}
        )
        x = resp.states[:, -1]
    return ys


def _mc_plants(params):
    base = kim_flexible_joint()
    fm, fl = base.friction[0].level, base.friction[1].level
    return [kim_flexible_joint(J=J, Fm=fm * a, F=fl * b) for J, a, b in params]


def _mc_chunk(params):
    """One worker task: a chunk of Monte-Carlo samples simulated in lockstep (simulate_batch)."""
    cpu0 = time.process_time()
    sols = simulate_batch(_mc_plants(params), _controller(), Step(STEP), 30.0)
    lcs = detect_limit_cycles(sols[0].t, [sol.y for sol in sols])
    out = [
        (c.present, c.amplitude, c.omega, s.stats.n_friction_events) for c, s in zip(lcs, sols, strict=True)
    ]
    return out, time.process_time() - cpu0


def monte_carlo(n=1000, workers=2, seed=0, chunks_per_worker=1):
    """``n`` runs of the 30 s step with J ~ U(0.1, 0.3) kg·m² and each friction level scaled by
    U(0.5, 1.5), in ``workers * chunks_per_worker`` lockstep batches on one process pool; returns
    (wall seconds, total worker CPU seconds, per-run results, sample parameters)."""
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(0.1, 0.3, n), rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 1.5, n)])
    n_chunks = max(1, min(n, workers * chunks_per_worker))
    chunks = [c.tolist() for c in np.array_split(P, n_chunks)]
    ex = local_pool(workers)
    list(ex.map(_mc_chunk, [chunks[0][:1]] * workers))  # started once and warm, as in a user's session
    t0 = time.perf_counter()
    parts = list(ex.map(_mc_chunk, chunks))
    wall = time.perf_counter() - t0
    return wall, sum(c for _, c in parts), [r for part, _ in parts for r in part], P


def _batch_vs_scalar(params) -> float:
    """Largest difference between lockstep and one-at-a-time simulation of the same samples."""
    ctrl = _controller()
    plants = _mc_plants(params)
    bat = simulate_batch(plants, ctrl, Step(STEP), 30.0)
    one = [simulate(p, ctrl, Step(STEP), 30.0) for p in plants]
    return max(float(np.max(np.abs(a.x - b.x))) for a, b in zip(bat, one, strict=True))


def run(pc_horizon: float = 2.0, mc_runs: int = 1000, verbose: bool = True) -> dict:
    log = print if verbose else (lambda *a, **k: None)
    plant, ctrl = kim_flexible_joint(), _controller()
    simulate(plant, ctrl, Step(STEP), 1.0)  # warm imports

    # cold: a new plant object each time (no friction modes kept from an earlier call), as a user's
    # single run; warm: the same plant again (modes, exponentials and Taylor stacks reused)
    t_ours, sol = _best_time(lambda: simulate(kim_flexible_joint(), ctrl, Step(STEP), 30.0), 7)
    t_warm, _ = _best_time(lambda: simulate(plant, ctrl, Step(STEP), 30.0), 7)
    tight = Stiff(rtol=1e-11, atol=1e-14, method="DOP853")
    t_ref, ref = _best_time(lambda: simulate(plant, ctrl, Step(STEP), 30.0, solver=tight), 1)
    err = float(np.max(np.abs(sol.y - ref.y)))
    log(
        f"ours, 30 s: {1e3 * t_ours:.1f} ms CPU ({1e3 * t_warm:.1f} ms repeated on the same plant; "
        f"{sol.stats.n_friction_events} friction events), "
        f"max |y - y_ref| = {err:.2e} V; reference (DOP853 1e-11 + events) {t_ref:.2f} s"
    )

    K = int(round(pc_horizon / T))
    t_ours_h, sol_h = _best_time(lambda: simulate(kim_flexible_joint(), ctrl, Step(STEP), pc_horizon), 15)
    err_h = float(np.max(np.abs(sol_h.y - ref.y[: K + 1])))
    t_pc, y_pc = _best_time(lambda: python_control_loop(plant, ctrl, pc_horizon), 1)
    err_pc = float(np.max(np.abs(y_pc - ref.y[: K + 1])))
    t_pcs, y_pcs = _best_time(lambda: python_control_loop(plant, ctrl, pc_horizon, 1e-3, "LSODA"), 1)
    err_pcs = float(np.max(np.abs(y_pcs - ref.y[: K + 1])))
    ratio = t_pc / t_ours_h
    log(
        f"first {pc_horizon:g} s, CPU: ours {1e3 * t_ours_h:.2f} ms (err {err_h:.1e} V); "
        f"python-control sign/RK45 max_step 1 ms {t_pc:.2f} s (err {err_pc:.1e} V) -> ratio {ratio:.0f}x; "
        f"python-control tanh(v/1e-3)/LSODA {t_pcs:.2f} s (err {err_pcs:.1e} V, "
        f"ratio {t_pcs / t_ours_h:.0f}x)"
    )

    t_mc, cpu_mc, res, P = monte_carlo(mc_runs)
    present = np.array([r[0] for r in res])
    amp = np.array([r[1] for r in res])
    log(
        f"Monte-Carlo {mc_runs} runs on 2 processes: {t_mc:.2f} s wall, {cpu_mc:.1f} s worker CPU "
        f"({cpu_mc / 2:.1f} s on 2 idle cores); limit cycle in {present.mean():.0%} "
        f"of runs, amplitude median {np.median(amp[present]) if present.any() else 0:.3g} V; "
        f"lockstep vs one-at-a-time on 10 samples: max |dx| = {_batch_vs_scalar(P[:10].tolist()):.1e}"
    )
    return {
        "ratio_vs_python_control": float(ratio),
        "monte_carlo_1000_s": float(t_mc),
        "monte_carlo_cpu_s": float(cpu_mc),
        "monte_carlo_cpu_per_run_ms": float(1e3 * cpu_mc / mc_runs),
        "monte_carlo_events_per_run": float(np.mean([r[3] for r in res])),
        "max_abs_error": err,
    }


if __name__ == "__main__":
    # through the module's import name: pool workers do not run this script, they import its functions
    from benchmarks import bench_simulation

    print(json.dumps(bench_simulation.run()))
