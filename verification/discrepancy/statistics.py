"""Closed-loop diagnosis from the reference alone (no logged command): compare statistics that the noise
fed back through the controller does not scramble.

On a bench the sensor noise goes through the controller, so a replay from ``r`` cannot follow the
record sample by sample once friction makes the loop hunt: the noise decides where the joint sticks.
What the noise leaves alone are the step envelope and the hunting's character. Per reference step the
features are: the time to half the step, the overshoot and its time, the mean error and the RMS
oscillation over the last 30 % of the segment, its rate of mean crossings (limit-cycle frequency) and
the fraction of time at rest (dwell). The replays run the whole loop with the spec's measurement chain
(the record's noise floor stands in for an unstated sensor noise) over a few noise streams, after a
pre-roll at the initial reference so that they start settled as the bench did. Each feature's
difference is scaled by its spread over the streams (with a floor per kind of feature); the scaled
differences are the residual the forward selection of :mod:`.selection` works on (one "sample" per
feature; at the right model they are about unit normal).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from servosynth.verification.discrepancy import effects as _effects
from servosynth.verification.discrepancy.command import sampled
from servosynth.verification.discrepancy.effects import apply_all
from servosynth.verification.discrepancy.model import Model, closed_replay
from servosynth.verification.references import Tabulated

N_STREAMS = 3


def segments(r: np.ndarray) -> list[tuple[int, int, float, float]]:
    """``(start, end, r_before, r_after)`` per reference change larger than 5 % of its range."""
    span = float(np.ptp(r)) or 1.0
    jumps = np.flatnonzero(np.abs(np.diff(r)) > 0.05 * span) + 1
    out = []
    edges = list(jumps) + [r.size]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a >= 10:
            out.append((int(a), int(b), float(r[a - 1]), float(r[a])))
    return out


def features(y: np.ndarray, segs, T: float, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Feature vector of ``y`` (one value per sample) and the floor of each feature's spread."""
    f, floor = [], []
    for a, b, r0, r1 in segs:
        seg = y[a:b]
        d = r1 - r0
        e = (seg - r0) / d  # 0 -> 1 for the ideal step
        half = np.flatnonzero(e >= 0.5)
        t_half = (half[0] if half.size else b - a) * T
        k_pk = int(np.argmax(e))
        tail = seg[int(0.7 * seg.size) :]
        dev = tail - tail.mean()
        crossings = np.count_nonzero(np.diff(np.sign(dev[np.abs(dev) > sigma])) != 0) if dev.size > 2 else 0
        rest = np.mean(np.abs(np.diff(tail)) < 2 * sigma) if tail.size > 2 else 1.0
        f += [
            t_half,
            (e[k_pk] - 1.0) * abs(d),
            k_pk * T,
            tail.mean() - r1,
            np.sqrt(np.mean(dev**2)),
            crossings / (tail.size * T),
            rest,
        ]
        floor += [T / 2, 2 * sigma, 2 * T, sigma, sigma, 0.2, 0.05]
    return np.asarray(f, float), np.asarray(floor, float)


def diagnose_closed(
    nominal: Model,
    controller,
    data,
    t_cmp,
    y_cmp,
    y0,
    sigma,
    K,
    T,
    measurement,
    warnings,
    *,
    effects,
    alpha,
    max_effects,
    wall0,
    say,
):
    from servosynth.verification.discrepancy.result import Diagnosis, verdict_of
    from servosynth.verification.discrepancy.selection import StepwiseSelection

    t_rel = data.t - data.t[0]
    r_s = data.r[np.clip(np.searchsorted(t_rel, np.arange(K + 1) * T, side="right") - 1, 0, None)]
    y_s = sampled(t_rel, data.y[:, 0], T, K)
    segs = segments(r_s)
    if not segs:
        from servosynth.verification.discrepancy.data import DataError

        raise DataError("the reference never changes: a closed-loop diagnosis from r needs reference steps")
    f_data, floor = features(y_s, segs, T, sigma)
    pre = int(np.ceil(max(100 * T, 10.0) / T))
    t_pre = pre * T
    ts = np.concatenate([[0.0], t_pre + np.arange(K + 1) * T])
    rs = np.concatenate([[r_s[0]], r_s])
    ref = Tabulated(ts, rs)  # the pre-roll holds r(0)
    base_loop = dict(nominal.loop)
    if not base_loop.get("sensor_noise"):
        base_loop["sensor_noise"] = sigma
    base = Model(nominal.plant, base_loop)
    n_sims = 0

    def feats(model: Model):
        nonlocal n_sims
        out = []
        for s in range(N_STREAMS):
            n_sims += 1
            sol = closed_replay(model, controller, ref, t_pre + K * T, y0, seed=s)
            if sol is None:
                return None, None
            out.append(features(sol.y_measured[pre:], segs, T, sigma)[0])
        out = np.array(out)
        return out.mean(axis=0), out.std(axis=0, ddof=1)

    def z_of(model: Model):
        mu, sd = feats(model)
        if mu is None:
            return np.full(f_data.size, np.nan)
        return (mu - f_data) / np.sqrt(np.maximum(sd, floor) ** 2 * (1 + 1 / N_STREAMS))

    z0 = z_of(base)
    if not np.all(np.isfinite(z0)):
        from servosynth.verification.discrepancy.data import DataError

        raise DataError("the nominal model's closed-loop replay diverges")
    sol0 = closed_replay(base, controller, ref, t_pre + K * T, y0, seed=0)
    u_peak = float(np.max(np.abs(sol0.u_command[pre:]))) or 1.0
    v_peak = np.max(np.abs(sol0.x[pre:]), axis=0)
    ctx = _effects.Context(base, T, u_peak, v_peak, "closed", False)
    cands = _effects.all_candidates(ctx, effects)
    say(f"closed-loop replay from r: {len(cands)} candidates, {f_data.size} features of {len(segs)} steps")
    sel = StepwiseSelection(
        base,
        cands,
        lambda vals: z_of(apply_all(base, vals)),
        z0,
        z0.size,
        1.0,
        gate=1.5,
        alpha=alpha,
        min_excess_drop=0.2,
        max_effects=max_effects,
        n_follow=6,
        say=say,
        white=True,
        look_ahead=False,  # its bar is set on sample-by-sample replays, not ~14 features
    ).run()
    fits = [replace(f, found_by="closed-loop statistics") for f in sel.fits]
    model = apply_all(nominal, sel.values) if fits else nominal
    y_before = np.interp(t_cmp, np.arange(K + 1) * T, sol0.y_measured[pre:])
    sol1 = (
        closed_replay(apply_all(base, sel.values), controller, ref, t_pre + K * T, y0, seed=0)
        if fits
        else sol0
    )
    y_after = np.interp(t_cmp, np.arange(K + 1) * T, sol1.y_measured[pre:]) if sol1 is not None else y_before
    z_rms0, z_rms1 = float(np.sqrt(np.mean(z0**2))), float(np.sqrt(sel.rss / z0.size))
    measurement = {
        **measurement,
        "features": f_data.tolist(),
        "feature_floor": floor.tolist(),
        "feature_rms_before": z_rms0,
        "feature_rms_after": z_rms1,
    }
    rms0 = float(np.sqrt(np.mean((y_before - y_cmp) ** 2)))
    rms1 = float(np.sqrt(np.mean((y_after - y_cmp) ** 2)))
    verdict = verdict_of(fits, sel.why_stopped, z_rms0, z_rms1, 1.0, sel.ambiguous)
    return Diagnosis(
        replay="closed",
        noise_floor=sigma,
        rms_before=rms0,
        rms_after=rms1,
        windows=(),
        missing_effects=tuple(fits),
        candidates=sel.rounds[0] if sel.rounds else (),
        second_round=sel.rounds[1] if len(sel.rounds) > 1 else (),
        verdict=verdict
        + " (closed-loop statistics: RMS of the feature differences in units of their spread)",
        t=t_cmp,
        y_data=y_cmp,
        y_before=y_before,
        y_after=y_after,
        nominal=nominal,
        model=model,
        n_points=int(z0.size),
        n_simulations=n_sims,
        wall_time_s=time.perf_counter() - wall0,
        refit_status=sel.refit_status,
        rounds=sel.rounds,
        ambiguous=sel.ambiguous,
        steps=sel.steps,
        measurement=measurement,
        warnings=tuple(warnings),
        n_effective=float(z0.size),
    )
