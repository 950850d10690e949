"""Model-discrepancy diagnosis: replay a measured run on the model, find where they disagree, name every
missing effect the data supports with its fitted size and interval, and show the residual shrink.

The loop is split at the logged signals (closed-loop identification practice):

* with the command ``u`` logged (``replay="split"``, the default then): the command log gives the
  delay (its change instants) and the held command per sample (:mod:`.command`); the controller is
  replayed from the logged ``y`` and ``r`` against it (a check of the gains and the command path);
  the plant alone is replayed from the held command through the amplifier chain. Plant-side effects
  (friction, inertia, stiffness, input gain, load torque, sensor filter) and effects after the log
  point (amplifier dead band, saturation, play, offset) are fitted on that plant replay,
  sample-by-sample against the logged ``y``: no noise is fed back, so nothing has to explain it.
* with only ``r`` (``replay="controller"``, the default then): the command the controller must have
  issued is rebuilt from the logged ``y`` and ``r`` (a controller replay, valid when the gains are
  the ones that ran) and the plant replayed from it as above. The rebuilt command misses the
  controller's response to its own sensor noise and ADC error, which its integrators turn into a
  random walk; the replay floor is measured by replays dithered with that response. Its integrators'
  state at the record start is unknown: it acts as a command offset, and under integral control a
  load torque is the same unknown, so ``constant_disturbance`` is not a candidate there and the offset
  is named as that state.
* ``replay="closed"``: the loop is replayed from the reference with the spec's measurement chain
  (sensor noise, ADC step) in it, over a few noise streams, and compared by statistics noise does
  not scramble (:mod:`.statistics`).

Several effects (:mod:`.selection`): forward selection (every remaining candidate fitted on top of
the selected ones, the best one added, then all selected refitted jointly), a likelihood-ratio gate
on the effective sample size of the coloured residual, a backward pass that drops any effect whose
removal the data does not object to, and no effect kept at its no-effect value. The result is a
:class:`~.result.Diagnosis`.

Look-alikes: the record decides between two candidates by their likelihood ratio on the whole
record (on the best's effective sample size). Candidates within its 95 % quantile of the best are
look-alikes the record cannot separate: the one named is chosen by the stated ranking rule
(:func:`~.selection.ranking_rule`), and the result says so, where (if anywhere) the two fitted
models part, and which experiment would separate them.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from servosynth.verification.discrepancy import command as _cmd
from servosynth.verification.discrepancy import effects as _effects
from servosynth.verification.discrepancy import residual as _res
from servosynth.verification.discrepancy.data import DataError, RunData
from servosynth.verification.discrepancy.effects import Candidate, apply_all
from servosynth.verification.discrepancy.fit import Fit, bic
from servosynth.verification.discrepancy.fit import effective_n as _effective_n
from servosynth.verification.discrepancy.model import LOOP_KEYS, Model, plant_replay
from servosynth.verification.discrepancy.result import Diagnosis, unexplained_part, verdict_of
from servosynth.verification.discrepancy.selection import StepwiseSelection


def model_from_spec(spec) -> Model:
    """The :class:`Model` of a spec object (its ``plant`` object and ``verification`` loop fields)."""
    v = getattr(spec, "verification", None)
    loop = {}
    if v is not None:
        vd = v.model_dump()
        loop = {k: vd[k] for k in LOOP_KEYS if vd.get(k) is not None}
    return Model(spec.plant, loop)


def _quiet_until(t, data: RunData, T: float) -> float:
    """End of the record's initial rest: the first reference change (or command change), >= T."""
    ends = [t[-1]]
    for s in (data.r, data.u):
        if s is not None:
            moved = np.flatnonzero(np.abs(s - s[0]) > 1e-9 + 1e-3 * (np.ptp(s) or 1.0))
            if moved.size:
                ends.append(t[moved[0]])
    return max(min(ends), T)


def diagnose(
    spec,
    controller,
    data: RunData,
    *,
    replay_mode: str | None = None,
    effects=None,
    gate: float = 1.15,
    alpha: float = 1e-3,
    min_excess_drop: float = 0.2,
    max_effects: int = 4,
    n_follow: int = 6,
    progress=None,
) -> Diagnosis:
    """Diagnose the model discrepancy of one measured run.

    Parameters
    ----------
    spec
        The spec object (``plant``, ``sample_time``, ``verification``) or a :class:`Model` (then
        ``controller`` must give ``T``).
    controller
        The spec's digital controller (``T``, ``initial_state``, ``step``), e.g. from the method's
        ``methods.get(kind).controller(spec, gains)``; None is allowed when the record has ``u``
        (the plant replay needs no controller).
    data : RunData
        The measured run; the record starts with the joint at rest and ``t = 0`` on a sample instant.
    replay_mode : {"split", "open", "controller", "closed"}, optional
        Default ``split`` when ``u`` was logged (``open``: the plant replay only, without the
        controller check), else ``controller`` (the command rebuilt from ``y`` and ``r``; ``closed``:
        step statistics of the loop replayed from ``r``).
    effects : iterable of str, optional
        Restrict the candidate effects (default: all of :data:`effects.MODULES`).
    gate : float
        The model "explains the data" when its RMS is at most ``gate`` times the noise floor.
    alpha, min_excess_drop
        Level of the likelihood-ratio test; smallest fraction of the residual variance above the
        noise floor that a new effect must explain.
    max_effects, n_follow
        At most this many effects; after the first round only the ``n_follow`` best-ranked
        remaining candidates are refitted.
    progress : callable, optional
        Called with a one-line message at each stage.

    Returns
    -------
    Diagnosis
    """
    wall0 = time.perf_counter()
    say = progress or (lambda msg: None)
    nominal = spec if isinstance(spec, Model) else model_from_spec(spec)
    T = float(controller.T) if controller is not None else float(spec.sample_time)
    if data.y.shape[1] != 1:
        raise DataError(
            f"{data.y.shape[1]} output columns ({', '.join(data.output_names)}), but the plant has one output"
        )
    mode = replay_mode or ("split" if data.u is not None else "controller")
    if mode in ("split", "open") and data.u is None:
        raise DataError(f"{mode} replay needs a column 'u' (the logged command)")
    if mode in ("closed", "controller") and (data.r is None or controller is None):
        raise DataError(f"{mode} replay needs a column 'r' and the controller's gains")
    t_rel = data.t - data.t[0]
    K = int(np.floor(t_rel[-1] / T + 1e-9))
    if K < 10:
        raise DataError(f"record of {t_rel[-1]:g} s is shorter than 10 sample times ({10 * T:g} s)")
    keep = t_rel <= K * T + 1e-12
    t_cmp, y_cmp = t_rel[keep], data.y[keep, 0]
    quiet = t_cmp < _quiet_until(t_rel, data, T)
    y0 = float(np.mean(y_cmp[quiet])) if quiet.any() else float(y_cmp[0])
    sigma = _res.noise_floor(t_cmp, y_cmp)
    measurement = _measurement(sigma, nominal)
    warnings = [measurement["note"]] if measurement.get("note") else []
    if mode == "closed":
        from servosynth.verification.discrepancy.statistics import diagnose_closed

        return diagnose_closed(
            nominal,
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
            effects=effects,
            alpha=alpha,
            max_effects=max_effects,
            wall0=wall0,
            say=say,
        )

    if mode == "controller":
        # no u in the record: the command the controller must have issued, from the logged y and r
        say(f"command rebuilt by the controller from the logged y and r: {K + 1} samples of T = {T:g} s")
        y_s = _cmd.sampled(t_rel, data.y[:, 0], T, K)
        r_s = data.r[np.clip(np.searchsorted(t_rel, np.arange(K + 1) * T, side="right") - 1, 0, None)]
        log = _cmd.CommandLog(_cmd.rebuilt_command(controller, y_s, r_s), None, None, 0, 0.0, False, 0.0)
        warnings.append(
            "no u in the record: the command is rebuilt from the logged y and r through the controller (the "
            "gains must be the ones that ran); its integrators' state at the record start is unknown and "
            "acts as a command offset, so a load torque under integral control and that offset are one "
            "unknown (log u, or start the record with the controller)"
        )
    else:
        say(f"command log: {data.n} rows, {K + 1} samples of T = {T:g} s")
        log = _cmd.command_log(t_rel, data.u, T, K, _cmd.stamp_error(data.t))
    ctrl = None
    if controller is not None and data.r is not None and mode == "split":
        r_s = data.r[np.clip(np.searchsorted(t_rel, np.arange(K + 1) * T, side="right") - 1, 0, None)]
        y_err = _cmd.sampled(t_rel, sigma * np.random.default_rng(0).standard_normal(t_rel.size), T, K)
        ctrl = _cmd.controller_replay(
            controller, _cmd.sampled(t_rel, data.y[:, 0], T, K), r_s, log.held, y_err
        )
        if not ctrl.consistent:
            warnings.append(
                f"the logged command is {ctrl.gain:.3g} x the controller replayed from the logged y and r "
                f"(± {ctrl.gain_sd:.2g}): check the gains file and the controller"
            )
    found_delay = None
    base = nominal
    if log.delay is not None:
        d0 = float(nominal.loop.get("computational_delay") or 0.0)
        lo, hi = log.delay_interval
        base = nominal.changed(computational_delay=min(log.delay, 0.999 * T))
        if not (lo - 1e-9 <= d0 <= hi + 1e-9) and abs(log.delay - d0) > 1e-3 * T:
            cand = Candidate(
                "delay",
                "computational_delay",
                "s",
                (0.0, T),
                d0,
                "controller output",
                loop_key="computational_delay",
            )
            found_delay = (cand, log.delay, (lo, hi))
        else:
            base = nominal.changed(computational_delay=d0)
    n_sims = 0

    def residual_of(model: Model) -> np.ndarray:
        nonlocal n_sims
        n_sims += 1
        rp = plant_replay(model, log.held, T, t_cmp, y0)
        return rp.y - y_cmp if rp.ok else np.full(t_cmp.size, np.nan)

    def rss(r):
        return float(r @ r) if np.all(np.isfinite(r)) else float("inf")

    n = t_cmp.size
    res_nom = residual_of(nominal)
    if not np.all(np.isfinite(res_nom)):
        raise DataError("the nominal model's replay of the logged command diverges")
    rss_nom = rss(res_nom)
    res0 = residual_of(base) if base is not nominal else res_nom
    u_peak = float(np.max(np.abs(log.held))) or 1.0
    rp_nom = plant_replay(base, log.held, T, t_cmp, y0)
    v_peak = np.nanmax(np.abs(rp_nom.x), axis=0) if rp_nom.x.size else np.zeros(0)
    ctx = _effects.Context(base, T, u_peak, v_peak, "plant", log.delay is not None)
    cands = _effects.all_candidates(ctx, effects)
    if mode == "controller" and getattr(getattr(controller, "structure", None), "n_integrators", 1):
        # the integrators' state at the record start is unknown: it acts as a command offset, and a
        # load torque under integral control is the same unknown (its twin through the linear plant)
        cands = [
            replace(c, where="controller integrators at the record start, or a load torque")
            if c.effect == "command_offset"
            else c
            for c in cands
            if c.effect != "constant_disturbance"
        ]
    # what the logged command's own resolution leaves in the replay: replays with the held command
    # dithered by its error (recorder step, recorder noise), against the plain replay
    floor = sigma
    if mode == "controller":
        # the rebuilt command misses the controller's response to its own sensor noise and ADC error
        # and has the record's noise at the samples instead: replays dithered by both, through the
        # controller (its integrators turn them into a random walk) and the plant
        s_ctrl = float(
            np.sqrt(
                (nominal.loop.get("sensor_noise") or sigma) ** 2
                + (nominal.loop.get("adc_step") or 0.0) ** 2 / 12
            )
        )
        rows = max(1.0, 0.5 * np.count_nonzero(t_rel <= K * T) / (K + 1))
        s_dy = float(np.sqrt(s_ctrl**2 + sigma**2 / rows))
        rng = np.random.default_rng(0)
        dev = []
        for _ in range(4):
            du = _cmd.noise_response(controller, s_dy * rng.standard_normal(log.held.size))
            dev.append(plant_replay(base, log.held + du, T, t_cmp, y0).y - rp_nom.y)
        s_in = float(np.sqrt(np.nanmean(np.square(dev))))
        floor = float(np.sqrt(sigma**2 + s_in**2)) if np.isfinite(s_in) else sigma
        measurement["rebuilt_command_noise"] = s_dy
        n_sims += 4
        if floor > 10 * sigma:
            warnings.append(
                f"the rebuilt command's replay floor is {floor / sigma:.0f} x the record's noise: an effect "
                "with a smaller signature is invisible from r alone; log u, or try --replay closed"
            )
    elif log.held_error > 0:
        rng = np.random.default_rng(0)
        e = log.held_error * np.sqrt(12) * (rng.random((2, log.held.size)) - 0.5)
        dev = [plant_replay(base, log.held + ei, T, t_cmp, y0).y - rp_nom.y for ei in e]
        s_in = float(np.sqrt(np.nanmean(np.square(dev))))
        floor = float(np.sqrt(sigma**2 + s_in**2)) if np.isfinite(s_in) else sigma
        n_sims += 2
    measurement["replay_floor"] = floor
    measurement["command_resolution"] = log.resolution
    say(
        f"plant replay: {len(cands)} candidates, {n} comparison points, noise floor {sigma:.3g}"
        f" (replay floor {floor:.3g})"
    )
    sel = StepwiseSelection(
        base,
        cands,
        lambda vals: residual_of(apply_all(base, vals)),
        res0,
        n,
        floor,
        gate=gate,
        alpha=alpha,
        min_excess_drop=min_excess_drop,
        max_effects=max_effects,
        n_follow=n_follow,
        say=say,
        t_of=lambda idx: t_cmp[idx],
    ).run()
    fits = list(sel.fits)
    if mode == "controller":
        fits = [replace(f, found_by="plant replay of the command rebuilt by the controller") for f in fits]
    if found_delay is not None:
        cand, value, interval = found_delay
        fits.insert(
            0,
            Fit(
                cand,
                value,
                float(np.sqrt(sel.rss / n)),
                sel.rss,
                n,
                bic(sel.rss, n, 1),
                False,
                0,
                f"measured from {log.n_changes} command changes ({100 * log.coverage:.0f} % consistent)",
                interval,
                "command log",
            ),
        )
    model = apply_all(base, sel.values) if fits else nominal
    res_after = residual_of(model) if fits else res_nom
    rms0 = float(np.sqrt(rss_nom / n))
    rms1 = float(np.sqrt(rss(res_after) / n))
    labels = _res.regimes(t_cmp, y_cmp, None, np.interp(t_cmp, np.arange(K + 1) * T, log.held), T=T)
    wins = tuple(_res.windows(t_cmp, res_nom, sigma, labels))
    best = sel.rounds[-1][0] if sel.rounds and sel.rounds[-1] else None
    verdict = verdict_of(fits, sel.why_stopped, rms0, rms1, floor, sel.ambiguous, gate=gate, best=best)
    return Diagnosis(
        replay=mode,
        noise_floor=sigma,
        rms_before=rms0,
        rms_after=rms1,
        windows=wins,
        missing_effects=tuple(fits),
        candidates=sel.rounds[0] if sel.rounds else (),
        second_round=sel.rounds[1] if len(sel.rounds) > 1 else (),
        verdict=verdict,
        t=t_cmp,
        y_data=y_cmp,
        y_before=res_nom + y_cmp,
        y_after=res_after + y_cmp,
        nominal=nominal,
        model=model,
        n_points=n,
        n_simulations=n_sims,
        wall_time_s=time.perf_counter() - wall0,
        refit_status=sel.refit_status,
        rounds=sel.rounds,
        ambiguous=sel.ambiguous,
        steps=sel.steps,
        command=log,
        controller=ctrl,
        measurement=measurement,
        warnings=tuple(warnings),
        n_effective=_effective_n(res_after),
        explained=not unexplained_part(rms1, floor, gate, None, fits),
    )


def _measurement(sigma: float, nominal: Model) -> dict:
    """The data's noise floor beside the spec's measurement chain (sensor noise, ADC step)."""
    s = float(nominal.loop.get("sensor_noise") or 0.0)
    q = nominal.loop.get("adc_step")
    spec_floor = float(np.sqrt(s**2 + (float(q) ** 2 / 12 if q else 0.0)))
    out = {"noise_floor": sigma, "spec_sensor_noise": s, "spec_adc_step": q, "spec_floor": spec_floor}
    if spec_floor > 0 and not 0.5 <= sigma / spec_floor <= 2.0:
        out["note"] = (
            f"the record's noise floor {sigma:.3g} is {sigma / spec_floor:.2g} x the spec's measurement "
            f"chain (sensor_noise {s:g}, adc_step {q}): update verification.sensor_noise / adc_step"
        )
    elif spec_floor == 0:
        out["note"] = (
            f"the spec states no measurement noise; the record's noise floor is {sigma:.3g} "
            "(verification.sensor_noise)"
        )
    return out
