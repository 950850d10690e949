"""Every benchmark of the project in one run: our time, a named peer's time, the ratio; then one JSON line.

Rows: sampled-data simulation against python-control (``bench_simulation.run()``), gain synthesis (IPOPT,
exact adjoint derivatives) against a plain scipy minimisation (BFGS on
``scipy.linalg.solve_discrete_lyapunov``) of the same cost from the same start, the hybrid
describing function against python-control's, μ* of the linear loop (exact eigenvalue crossings) against
a bisection on eigenvalues, and sweep throughput with local processes against a Dask LocalCluster with the
same worker count, and the SCARA pick-and-place with CasADi's CVODES against scipy's Radau at matched
accuracy. ``python -m benchmarks.run [--quick]``; a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

# one BLAS thread (unless set): every row is one process on one core, and on a shared machine a second
# BLAS thread waiting for a busy core stalls mid-size factorisations by 10x (Dask workers and our pool
# workers run with one thread too)
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402  (after the BLAS thread settings)

ROOT = Path(__file__).resolve().parents[1]


def _best(fn, repeat=3):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _kim():
    import yaml

    from servosynth.methods.delayed_output_lq import problems as m
    from servosynth.spec import parse_spec

    data = yaml.safe_load((ROOT / "examples" / "kim_flexible_joint.yaml").read_text())
    return data, parse_spec(data), m


def bench_simulation(quick):
    from benchmarks import bench_simulation

    r = bench_simulation.run(mc_runs=200 if quick else 1000, verbose=False)
    rows = [
        (
            "simulation: Kim 30 s step vs python-control (matched accuracy)",
            None,
            None,
            r["ratio_vs_python_control"],
            f"max |error| {r['max_abs_error']:.2g}",
        )
    ]
    n_runs = 200 if quick else 1000
    rows.append(
        (
            f"Monte-Carlo {n_runs} runs, 2 processes (shared pool)",
            r["monte_carlo_1000_s"],
            None,
            None,
            f"{r['monte_carlo_cpu_per_run_ms']:.2f} ms worker CPU per run; physical limit: {n_runs} runs × "
            f"600 samples × a 4×4 update = {n_runs * 600 * 32 / 1e6:.0f} Mflop, about 0.01 s; the rest is "
            f"the per-sample overhead of locating {r['monte_carlo_events_per_run']:.0f} friction events per "
            "run in lockstep (numpy calls, about the same for 100 runs as for 500) and the per-plant "
            "mode setup",
        )
    )
    return rows, r


def scipy_cost(prob):
    """The cost (8) the plain way: one ``scipy.linalg.solve_discrete_lyapunov`` per evaluation."""
    from scipy.linalg import solve_discrete_lyapunov

    loop, z0, W0 = prob.loop, prob.z0(), prob.weights(prob.loop)

    def J(K):
        Acl = loop.closed_loop(K)
        if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1.0:
            return np.inf
        KS = K @ loop.S
        return float(z0 @ solve_discrete_lyapunov(Acl.T, W0 + prob.R * np.outer(KS, KS)) @ z0)

    return J


def bench_synthesis():
    from scipy.optimize import minimize

    data, spec, m = _kim()
    prob, _ = m.problem(spec, m.structure(spec))
    K0 = np.array([data["paper"]["gains"][k] for k in prob.structure.gain_names])
    t_ours, res = _best(lambda: prob.solve(n_starts=1, initial_gains=K0), 3)
    J = scipy_cost(prob)
    t_peer, s = _best(lambda: minimize(J, K0, method="BFGS", options={"gtol": 1e-9, "maxiter": 2000}), 3)
    note = (
        f"J ours {res.cost:.8g} ({res.status}, {res.iterations} it), scipy BFGS {s.fun:.8g} "
        f"({s.nit} it, {s.nfev} cost evaluations), relative difference {abs(res.cost - s.fun) / s.fun:.1e}; "
        f"spectral-radius bound {'active' if res.constraint_active else 'inactive'}"
    )
    return [
        (
            "gain synthesis from eq (11): IPOPT vs scipy BFGS on the same J",
            t_ours,
            t_peer,
            t_peer / t_ours,
            note,
        )
    ], {"synthesis_s": t_ours, "synthesis_scipy_s": t_peer}


def kim_robust_problem():
    """examples/kim_robust.yaml as a :class:`PlantSetProblem` (without the app layer)."""
    import yaml

    from servosynth.plants import KimParameters, kim_flexible_joint
    from servosynth.synthesis.delayed_output import DelayedOutputStructure
    from servosynth.synthesis.plant_set_design import DesignConstraints, PlantSet, PlantSetProblem

    d = yaml.safe_load((ROOT / "examples" / "kim_robust.yaml").read_text())
    m, r = d["method"], d["requirements"]
    section = m["plant_set"]
    ps = PlantSet.over_parameter(
        kim_flexible_joint,
        section["parameter"],
        KimParameters().as_dict(),
        scale=tuple(section["scale"]),
        n=section["n"],
    )
    req = DesignConstraints(
        overshoot=r["overshoot"],
        settling_time=r["settling_time"],
        max_limit_cycle_amplitude=m["max_limit_cycle_amplitude"],
        limit_cycle_cut=m["limit_cycle_element"],
    )
    st = DelayedOutputStructure(d["sample_time"], m["h"], m["n_delays"], m["integrators"])
    return PlantSetProblem(ps, st, np.diag(m["Q"]), m["R"], m["initial_condition"], req, m["objective"])


def bench_robust():
    """Robust synthesis (IPOPT, exact derivatives, every requirement a constraint) against scipy's
    Nelder-Mead on the same worst-case cost plus exact penalties, from the same start."""
    from scipy.optimize import minimize

    from servosynth.synthesis.delayed_output import DelayedOutputController
    from servosynth.synthesis.describing_function import predict_limit_cycles
    from servosynth.synthesis.plant_set_design import step_figures

    prob = kim_robust_problem()
    r, T = prob.constraints, prob.structure.T
    K0 = prob.members[prob.plant_set.nominal].solve(n_starts=1).controller.gains  # common start
    t0 = time.perf_counter()
    res = prob.solve(n_starts=1, initial_gains=K0)
    t_ours = time.perf_counter() - t0
    costs = [scipy_cost(m) for m in prob.members]
    J0, n = max(c(K0) for c in costs), int(np.ceil(r.horizon_s() / T)) + 1
    n_eval = 0

    def penalised(K):  # max J_i / J0 + 10 * sum of violations scaled by their limits
        nonlocal n_eval
        n_eval += 1
        f, viol = -np.inf, 0.0
        for c, m in zip(costs, prob.members, strict=True):
            rho = m.loop.spectral_radius(K)
            if rho >= 1.0:
                return 1e3 * rho
            os_, ts = step_figures(m.loop.step_response(K, n), T, r.settling_band)
            ctrl = DelayedOutputController(prob.structure, K)
            M1 = max(
                (p.M1 for p in predict_limit_cycles(m.plant, ctrl, cut="motor") if p.stable), default=0.0
            )
            viol += max(0.0, (rho - prob.rmax) / (1 - prob.rmax)) + max(0.0, os_ - r.overshoot) / r.overshoot
            viol += max(0.0, min(ts, 10 * r.settling_time) - r.settling_time) / r.settling_time
            viol += max(0.0, M1 - r.max_limit_cycle_amplitude) / r.max_limit_cycle_amplitude
            f = max(f, c(K) / J0)
        return f + 10.0 * viol

    t0 = time.perf_counter()
    s = minimize(penalised, K0, method="Nelder-Mead", options={"maxfev": 3000, "xatol": 1e-6, "fatol": 1e-9})
    t_peer = time.perf_counter() - t0
    peer = prob.evaluate(s.x)
    peer_ok = all(p.passed for p in peer)
    peer_J = max(p.cost for p in peer)
    note = (
        f"{len(prob.plant_set)} plants; worst J ours {res.objective_value:.6g} ({res.status}, "
        f"{res.iterations} it, requirements {'met' if res.feasible else 'NOT met'}), "
        f"Nelder-Mead {peer_J:.6g} ({n_eval} evaluations, "
        f"requirements {'met' if peer_ok else 'NOT met'}); worst predicted M1 ours "
        f"{max(p.predicted_limit_cycle['M1'] for p in res.plants):.4g} V, Nelder-Mead "
        f"{max((p.predicted_limit_cycle or {'M1': 0})['M1'] for p in peer):.4g} V"
    )
    return [
        (
            "robust synthesis, Kim load range: IPOPT vs scipy Nelder-Mead on penalties",
            t_ours,
            t_peer,
            t_peer / t_ours,
            note,
        )
    ], {"robust_synthesis_s": t_ours, "robust_synthesis_scipy_s": t_peer}


def bench_describing_function():
    import control

    from servosynth.synthesis.delayed_output import DelayedOutputController
    from servosynth.synthesis.describing_function import predict_limit_cycles, saturation_df

    data, spec, m = _kim()
    plant = spec.plant.build()
    c = DelayedOutputController.from_dict(m.structure(spec).sampled, data["paper"]["gains"])
    t_pred, an = _best(lambda: predict_limit_cycles(plant, c, cut="motor"), 3)
    A = np.geomspace(0.5, 50, 2000)
    t_ours, ours = _best(lambda: saturation_df(A, 1.0), 5)
    sat = control.saturation_nonlinearity(1.0)
    t_peer, peer = _best(lambda: control.describing_function(sat, A), 2)
    err = float(np.max(np.abs(np.asarray(ours) - np.asarray(peer))))
    return [
        (
            "limit-cycle prediction, Kim L1 (1500-point scan + root solve)",
            t_pred,
            None,
            None,
            f"{len(an)} intersection(s)",
        ),
        (
            "saturation DF at 2000 amplitudes vs control.describing_function",
            t_ours,
            t_peer,
            t_peer / t_ours,
            f"max |difference| {err:.1e}",
        ),
    ], {"df_prediction_s": t_pred}


def bench_mu_star():
    import yaml

    from servosynth.plants.kang_scara import KangScara, KangScaraParameters, surrogate_parasitics
    from servosynth.spec_base import as_matrix
    from servosynth.synthesis.robust_deterministic import (
        design,
        frozen_forms,
        full_loop,
        linear_mu_star,
        stable_intervals,
    )

    md = yaml.safe_load((ROOT / "examples" / "kang_scara.yaml").read_text())["method"]
    robot = KangScara(KangScaraParameters(), surrogate_parasitics())
    d = design(
        robot,
        as_matrix(md["Q"], "Q", (4, 4)),
        md["gamma0"],
        md["gamma1"],
        md["epsilon"],
        md["rho"],
        lmi=False,
    )
    ((_, _, spf),) = frozen_forms(robot, [np.pi / 2], [0.0])
    As, Af = full_loop(spf, d.Kbar, d.gamma1)

    def bisect():  # the plain way: bisection on eigenvalues, assuming one crossing
        lo, hi = 1e-7, 1.0
        for _ in range(50):
            mid = np.sqrt(lo * hi)
            stable = np.max(np.linalg.eigvals(As + Af / mid).real) < 0
            lo, hi = (mid, hi) if stable else (lo, mid)
        return lo

    t_peer, mu_b = _best(bisect, 15)
    t_ours, mu = _best(lambda: linear_mu_star(spf, d.Kbar, d.gamma1), 15)
    (dense,) = stable_intervals(As, Af, crossings="dense")
    return [
        (
            "μ* of the linear SCARA loop (one frozen configuration): every crossing vs eigenvalue bisection",
            t_ours,
            t_peer,
            t_peer / t_ours,
            f"μ* ours {mu:.10g} s (dense 406-order pencil: {1 / dense[0]:.10g} s), bisection {mu_b:.4g} s",
        )
    ], {"mu_star_s": t_ours, "mu_star_bisection_s": t_peer}


def bench_scara_task():
    """The example's pick-and-place (digital design, 8 ms ZOH, 3.8 ms delay, stick-slip friction, 25
    parasitic states): CVODES vs scipy's Radau, each at the loosest tolerance of a decade grid that gets
    within 1e-6 rad of a tight reference (CVODES at rtol 1e-10) at every sample; CPU seconds, one run."""
    import yaml

    from servosynth.plants.kang_scara import KangScara
    from servosynth.spec_base import as_matrix
    from servosynth.synthesis.robust_deterministic import design
    from servosynth.verification import kang
    from servosynth.verification.robot import Cvodes, ScipyImplicit

    ex = yaml.safe_load((ROOT / "examples" / "kang_scara.yaml").read_text())
    md, t = ex["method"], ex["method"]["task"]
    robot = KangScara()
    Q = as_matrix(md["Q"], "Q", (4, 4))
    d = design(robot, Q, md["gamma0"], md["gamma1"], md["epsilon"], md["rho"], lmi=False)
    task = kang.PickAndPlace(
        tuple(map(tuple, t["waypoints"])), tuple(t["durations"]), t["t_pick"], t["t_place"]
    )
    ts = np.arange(0.0, task.t_final, ex["sample_time"])
    run = kang.simulate_robot

    def simulate(solver, rtol):
        kang.simulate_robot = lambda *a, **k: run(*a, **{**k, "solver": solver})
        try:
            c0 = time.process_time()
            sol = kang.simulate_task(
                robot,
                d,
                task,
                sample_time=ex["sample_time"],
                computational_delay=md["computational_delay"],
                rtol=rtol,
                atol=rtol * 1e-2,
            )
            return time.process_time() - c0, sol
        finally:
            kang.simulate_robot = run

    def at_samples(sol):
        return sol.q[np.searchsorted(sol.t, ts, side="right") - 1]

    _, ref = simulate(Cvodes(), 1e-10)
    q_ref = at_samples(ref)
    out = {}
    for name, solver in (("cvodes", Cvodes()), ("radau", ScipyImplicit("Radau"))):
        for rtol in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
            cpu, sol = simulate(solver, rtol)
            err = float(np.max(np.abs(at_samples(sol) - q_ref)))
            if err <= 1e-6:
                out[name] = (cpu, err, rtol, sol.stats["n_events"])
                break
    (tc, ec, rc, nc), (tr, er, rr, nr) = out["cvodes"], out["radau"]
    note = (
        f"max |q − q_ref| at the samples: CVODES {ec:.1e} rad (rtol {rc:g}), Radau {er:.1e} rad "
        f"(rtol {rr:g}); {nc} / {nr} friction events; reference CVODES rtol 1e-10"
    )
    return [
        (
            "SCARA pick-and-place (digital, delay, stick-slip): CVODES vs scipy Radau at 1e-6 rad",
            tc,
            tr,
            tr / tc,
            note,
        )
    ], {
        "scara_task_s": tc,
        "scara_task_scipy_radau_s": tr,
        "scara_task_error_rad": ec,
        "scara_task_scipy_radau_error_rad": er,
    }


def bench_sweep(quick):
    from distributed import LocalCluster

    from servosynth.sweep import grid_points, parse_vary, run_sweep

    data, _, _ = _kim()
    g = {"gains": data["paper"]["gains"]}
    n = 4 if quick else 6
    pts = grid_points(
        [parse_vary(f"friction_scale=0.5:2:{n}"), parse_vary(f"load_inertia_scale=0.5:1.5:{n}")]
    )
    run_sweep(data, g, pts[:2], workers=2, progress=False)  # warm the import caches
    local = run_sweep(data, g, pts, workers=2, progress=False)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cl:
        run_sweep(data, g, pts[:2], scheduler=cl.scheduler_address, progress=False)
        dask = run_sweep(data, g, pts, scheduler=cl.scheduler_address, progress=False)
    same = local.frame.equals(dask.frame)
    return [
        (
            f"sweep, {len(pts)} Kim points: local processes (2) vs Dask LocalCluster (2 workers)",
            local.wall_time_s,
            dask.wall_time_s,
            dask.wall_time_s / local.wall_time_s,
            f"{local.points_per_s:.2f} vs {dask.points_per_s:.2f} points/s; identical results: {same}",
        )
    ], {"sweep_local_points_per_s": local.points_per_s, "sweep_dask_points_per_s": dask.points_per_s}


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    osname = f"{platform.system()} {platform.release()}"
    blas = os.environ.get("OPENBLAS_NUM_THREADS")
    return f"{cpu}, {n} cores available, Python {platform.python_version()}, {osname}, BLAS threads {blas}"


def _fmt(x, unit=""):
    return "—" if x is None else f"{x:.3g}{unit}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller Monte-Carlo and sweep")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows, figures = [], {}
    for name, fn in (
        ("simulation", lambda: bench_simulation(args.quick)),
        ("synthesis", bench_synthesis),
        ("robust_synthesis", bench_robust),
        ("describing_function", bench_describing_function),
        ("mu_star", bench_mu_star),
        ("scara_task", bench_scara_task),
        ("sweep", lambda: bench_sweep(args.quick)),
    ):
        try:
            r, f = fn()
            rows += r
            figures.update({k: v for k, v in f.items() if isinstance(v, int | float)})
        except Exception as exc:  # one broken benchmark must not hide the others
            rows.append((f"{name}: FAILED {type(exc).__name__}: {exc}", None, None, None, ""))
        print(f"  [{name} done, {time.perf_counter() - t0:.0f} s]", file=sys.stderr)
    print(f"machine: {machine()}")
    print("| benchmark | ours (s) | peer (s) | peer / ours | note |")
    print("|---|---|---|---|---|")
    for b, ours, peer, ratio, note in rows:
        print(f"| {b} | {_fmt(ours)} | {_fmt(peer)} | {_fmt(ratio, '×')} | {note} |")
    figures["total_s"] = time.perf_counter() - t0
    figures["rows"] = [{"benchmark": b, "ours_s": o, "peer_s": p, "ratio": r} for b, o, p, r, _ in rows]
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
