"""Discrepancy diagnosis: a 30 s bench record of Kim's joint (two hidden effects) against every candidate,
and the table of hidden-effect cases in the README.

Row: ``diagnose`` with default options (split replay, forward selection over every candidate with joint
refits) against a named peer on the same plant replay: scipy ``least_squares`` fitting all candidate
parameters at once from the nominal model (what one does without a selection). One process. The peer's
answer names every parameter it moved; ours the hidden set.

    python -m benchmarks.bench_discrepancy            # the benchmark row
    python -m benchmarks.bench_discrepancy --table    # the README table (every case of benchrigs/joint.py)
    python -m benchmarks.bench_discrepancy --table --r-only [--replay closed]   # the same records without u
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _setup(name, t_final=None, seed_offset=0, r_only=False):
    from benchrigs import joint as br
    from servosynth import methods
    from servosynth.spec import load_spec
    from servosynth.verification.discrepancy import from_arrays

    spec_path, gains_path, rec, truth = br.make_case(name, t_final=t_final, seed_offset=seed_offset)
    spec = load_spec(spec_path)
    ctl = methods.get(spec.method.kind).controller(spec, json.loads(gains_path.read_text())["gains"])
    return spec, ctl, from_arrays(rec.t, rec.y, rec.r, None if r_only else rec.u), truth


def _peer(spec, data, T):
    """All candidates at once by least squares on the same plant replay (no selection)."""
    from scipy.optimize import least_squares

    from servosynth.verification.discrepancy import effects as fx
    from servosynth.verification.discrepancy.command import command_log
    from servosynth.verification.discrepancy.fit import Scale
    from servosynth.verification.discrepancy.model import plant_replay
    from servosynth.verification.discrepancy.workflow import model_from_spec

    m = model_from_spec(spec)
    t = data.t - data.t[0]
    K = int(np.floor(t[-1] / T + 1e-9))
    log = command_log(t, data.u, T, K)
    base = m.changed(computational_delay=log.delay or 0.0)
    keep = t <= K * T
    u_peak = float(np.abs(log.held).max())
    x_peak = np.abs(plant_replay(base, log.held, T, t[keep], 0.0).x).max(axis=0)
    cands = fx.all_candidates(fx.Context(base, T, u_peak, x_peak, "plant", True))
    sc = [Scale(c) for c in cands]

    def res(x):
        vals = {c: s.back(xi) for c, s, xi in zip(cands, sc, x, strict=True)}
        r = plant_replay(fx.apply_all(base, vals), log.held, T, t[keep], 0.0).y - data.y[keep, 0]
        return np.where(np.isfinite(r), r, 1.0)

    x0 = np.array([s.to(c.nominal) for c, s in zip(cands, sc, strict=True)])
    sol = least_squares(res, x0, bounds=(0, 1), diff_step=2e-3, max_nfev=40 * len(cands))
    moved = [c.key for c, s, x in zip(cands, sc, sol.x, strict=True) if abs(x - s.to(c.nominal)) > 0.01]
    return len(cands), float(np.sqrt(np.mean(sol.fun**2))), moved, sol.nfev


def run(verbose=True):
    from servosynth.verification.discrepancy import diagnose

    spec, ctl, data, truth = _setup("kim/delay+load_torque", t_final=30.0)
    t0 = time.perf_counter()
    d = diagnose(spec, ctl, data)
    ours = time.perf_counter() - t0
    n_cands = len(d.candidates)
    t0 = time.perf_counter()
    n_peer, rms_peer, moved, nfev = _peer(spec, data, ctl.T)
    peer = time.perf_counter() - t0
    row = {
        "name": f"diagnose: Kim 30 s record, {n_cands} candidates, delay + load torque hidden",
        "ours_s": ours,
        "peer_s": peer,
        "ratio": peer / ours,
        "note": (
            f"ours names {', '.join(d.names)} (RMS {d.rms_after:.3g}, floor {d.noise_floor:.3g}, "
            f"{d.n_simulations} replays); peer least_squares on all {n_peer}: RMS {rms_peer:.3g}, moves "
            f"{len(moved)} parameters ({nfev} evaluations)"
        ),
    }
    if verbose:
        print(
            f"{row['name']}: ours {ours:.1f} s, peer {peer:.1f} s, peer/ours {row['ratio']:.2f}x; "
            f"{row['note']}"
        )
    return row


def table(t_kim=20.0, r_only=False, replay=None, cases=None):
    """Markdown rows: case, named effects, fitted vs true, RMS before -> after vs floor, time
    (``r_only``: the records without their u column, replayed as ``replay``)."""
    from benchrigs import joint as br
    from servosynth.verification.discrepancy import diagnose

    lines = [
        "| case | hidden (true) | named (fitted, 95 % interval) | RMS before → after | replay floor | time |",
        "|---|---|---|---|---|---|",
    ]
    print("\n".join(lines))
    for name in cases or br.CASES:
        spec, ctl, data, truth = _setup(
            name, t_final=t_kim if name.startswith("kim") else None, r_only=r_only
        )
        d = diagnose(spec, ctl, data, replay_mode=replay)
        true = ", ".join(f"{k} {v:g}" for k, v in truth.items()) or "none"
        named = (
            ", ".join(
                f"{f.effect} {f.value:.4g} [{f.interval[0]:.4g}, {f.interval[1]:.4g}]"
                for f in d.missing_effects
            )
            or "none"
        )
        if d.ambiguous:
            named += "; look-alike: " + ", ".join(a.effects[1].split("[")[0] for a in d.ambiguous)
        lines.append(
            f"| {name} | {true} | {named} | {d.rms_before:.3g} → {d.rms_after:.3g} | "
            f"{d.measurement.get('replay_floor', 1.0):.3g} | {d.wall_time_s:.1f} s |"
        )
        print(lines[-1], flush=True)
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--r-only", action="store_true", help="the table's records without their u column")
    ap.add_argument("--replay", choices=("controller", "closed"), help="with --r-only (default controller)")
    ap.add_argument("--cases", help="comma-separated case names (default: all)")
    args = ap.parse_args()
    if args.table:
        cases = args.cases.split(",") if args.cases else None
        table(r_only=args.r_only, replay=args.replay, cases=cases)  # prints each row as it is done
    else:
        print(json.dumps(run()))
