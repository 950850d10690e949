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

Several effects: forward selection (every remaining candidate fitted on top of the selected ones,
the best one added, then all selected refitted jointly), a likelihood-ratio gate on the effective
sample size of the coloured residual, a backward pass that drops any effect whose removal the data
does not object to, and no effect kept at its no-effect value.

Look-alikes: the record decides between two candidates by their likelihood ratio on the whole
record (on the best's effective sample size). Candidates within its 95 % quantile of the best are
look-alikes the record cannot separate: the one named is chosen by the stated ranking rule
(:func:`ranking_rule`), and the result says so, where (if
anywhere) the two fitted models part, and which experiment would separate them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2

from servosynth.verification.discrepancy import command as _cmd
from servosynth.verification.discrepancy import effects as _effects
from servosynth.verification.discrepancy import residual as _res
from servosynth.verification.discrepancy.data import DataError, RunData
from servosynth.verification.discrepancy.effects import Candidate, apply_all
from servosynth.verification.discrepancy.fit import (
    Fit,
    Scale,
    bic,
    fit_candidate,
    lr_statistic,
    polish,
    refit,
)
from servosynth.verification.discrepancy.fit import effective_n as _effective_n
from servosynth.verification.discrepancy.model import LOOP_KEYS, Model, plant_replay
from servosynth.verification.discrepancy.separate import separating_experiment


def ranking_rule(cands) -> str:
    """The order in which look-alikes the record cannot separate are named (each candidate's
    ``preference``: the more common physical cause first), as the output states it."""
    by = {}
    for c in cands:
        by.setdefault(c.preference, set()).add(c.effect)
    order = " > ".join(" = ".join(sorted(by[k])) for k in sorted(by))
    return f"named by the ranking rule (the more common physical cause first): {order}"


@dataclass(frozen=True)
class Ambiguity:
    """Two look-alike candidates the record cannot separate: ``effects`` = (named, other).

    ``lr``: likelihood-ratio statistic between the two fits on the whole record (below the 95 %
    quantile). The named one is chosen by ``rule`` (:func:`ranking_rule`), not by the data.
    ``n_parting``: samples where the two fitted models' outputs differ by more than twice the floor
    (``where``: their time span, s; 0 and None: nowhere in the record). ``separate_by``: the
    experiment that would separate them. ``decided_by``: "ranking rule", or "lower residual" for two
    look-ahead pairs (``effects`` then names each pair as ``"a + b"``).
    """

    effects: tuple[str, ...]
    lr: float
    separate_by: str
    rule: str = ""
    n_parting: int = 0
    where: tuple[float, float] | None = None
    decided_by: str = "ranking rule"

    def as_dict(self) -> dict:
        return {
            "effects": list(self.effects),
            "lr": self.lr,
            "separate_by": self.separate_by,
            "decided_by": self.decided_by,
            "rule": self.rule,
            "n_parting": self.n_parting,
            "where": list(self.where) if self.where else None,
        }


@dataclass(frozen=True)
class Diagnosis:
    """Result of :func:`diagnose`.

    ``t`` are the comparison instants (s from the record start), ``y_data`` the measurement there,
    ``y_before``/``y_after`` the nominal and updated models' replays. ``missing_effects`` are the
    named effects, each with its interval and the replay that found it (empty: ``none``);
    ``candidates`` every first-round fit sorted by score, ``rounds`` the fits of every round of the
    forward selection (``second_round`` is ``rounds[1]``). ``model`` is the updated model.
    ``ambiguous``: look-alikes of a named effect the record cannot separate (the one named is the
    first in :func:`ranking_rule`, and each entry says so). ``explained``: the updated replay is
    within ``gate`` times the replay floor (False: the verdict says what the search reached and
    that the record holds more than the candidates describe).
    """

    replay: str
    noise_floor: float
    rms_before: float
    rms_after: float
    windows: tuple[_res.Window, ...]
    missing_effects: tuple[Fit, ...]
    candidates: tuple[Fit, ...]
    second_round: tuple[Fit, ...]
    verdict: str
    t: np.ndarray
    y_data: np.ndarray
    y_before: np.ndarray
    y_after: np.ndarray
    nominal: Model
    model: Model
    n_points: int
    n_simulations: int
    wall_time_s: float
    refit_status: str = ""
    rounds: tuple[tuple[Fit, ...], ...] = ()
    ambiguous: tuple[Ambiguity, ...] = ()
    steps: tuple[dict, ...] = ()
    command: _cmd.CommandLog | None = None
    controller: _cmd.ControllerReplay | None = None
    measurement: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    n_effective: float = 0.0
    explained: bool = True

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.effect for f in self.missing_effects) or ("none",)

    def as_dict(self, updated_spec: str | None = None) -> dict:
        """The JSON contract of ``servosynth diagnose --out`` (plus explanatory fields)."""
        return {
            "replay": self.replay,
            "noise_floor": self.noise_floor,
            "rms_before": self.rms_before,
            "rms_after": self.rms_after,
            "windows": [w.as_dict() for w in self.windows],
            "missing_effects": [
                {
                    "name": f.effect,
                    "parameters": f.parameters,
                    "rms_after": f.rms,
                    "where": f.where,
                    "unit": f.unit,
                    "nominal": f.nominal,
                    "interval": list(f.interval) if f.interval else None,
                    "found_by": f.found_by,
                }
                for f in self.missing_effects
            ],
            "candidates": [f.as_dict() for f in self.candidates],
            "second_round": [f.as_dict() for f in self.second_round],
            "rounds": [[f.as_dict() for f in r] for r in self.rounds],
            "steps": list(self.steps),
            "ambiguous": [a.as_dict() for a in self.ambiguous],
            "command_log": self.command.as_dict() if self.command else None,
            "controller_replay": self.controller.as_dict() if self.controller else None,
            "measurement": self.measurement,
            "warnings": list(self.warnings),
            "updated_spec": updated_spec,
            "verdict": self.verdict,
            "explained": self.explained,
            "n_points": self.n_points,
            "n_effective": self.n_effective,
            "n_simulations": self.n_simulations,
            "wall_time_s": self.wall_time_s,
            "refit": self.refit_status,
        }

    def plot(self):
        """Overlay of data, nominal and updated replays; residuals with the noise band and windows."""
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
        a1.plot(self.t, self.y_data, ".", ms=2, color="k", label="measured")
        a1.plot(self.t, self.y_before, lw=1.2, label=f"nominal (RMS {self.rms_before:.3g})")
        if self.missing_effects:
            a1.plot(
                self.t, self.y_after, lw=1.2, label=f"+ {' + '.join(self.names)} (RMS {self.rms_after:.3g})"
            )
        a1.set_ylabel("output")
        a1.legend(fontsize=8)
        a2.plot(self.t, self.y_before - self.y_data, lw=1, label="residual, nominal")
        if self.missing_effects:
            a2.plot(self.t, self.y_after - self.y_data, lw=1, label="residual, updated")
        a2.axhspan(-self.noise_floor, self.noise_floor, color="grey", alpha=0.25, label="noise floor ±1σ")
        for i, w in enumerate(self.windows):
            a2.axvspan(w.t0, w.t1, color="C3", alpha=0.12, label="residual above floor" if i == 0 else None)
        a2.set_ylabel("model − data")
        a2.set_xlabel("t (s, from record start)")
        a2.legend(fontsize=8)
        a1.set_title(self.verdict, fontsize=9)
        fig.tight_layout()
        return fig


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
    sel = _select(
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
    )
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
    verdict = _verdict(fits, sel.why_stopped, rms0, rms1, floor, sel.ambiguous, gate=gate, best=best)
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
        explained=not _unexplained(rms1, floor, gate, None, fits),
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


@dataclass(frozen=True)
class _Selection:
    values: dict
    fits: tuple[Fit, ...]
    rss: float
    rounds: tuple[tuple[Fit, ...], ...]
    ambiguous: tuple[Ambiguity, ...]
    steps: tuple[dict, ...]
    why_stopped: str
    refit_status: str


def _select(
    base,
    cands,
    residual_of_vals,
    res0,
    n,
    sigma,
    *,
    gate,
    alpha,
    min_excess_drop,
    max_effects,
    n_follow,
    say,
    white=False,
    t_of=None,
    look_ahead=True,
) -> _Selection:
    """Forward selection with joint refits, then a backward pass and the no-effect check (``white``:
    the residual's entries are independent, e.g. scaled feature differences; ``t_of`` maps residual
    indices to times, s; ``look_ahead``: try pairs when no single step passes far above the floor,
    :func:`_look_ahead`)."""
    t_of = t_of or (lambda idx: np.asarray(idx, float))
    effective_n = (lambda r: float(np.size(r))) if white else _effective_n

    def rss_of(vals):
        r = residual_of_vals(vals)
        return float(r @ r) if np.all(np.isfinite(r)) else float("inf")

    looked = False

    def try_pair(round_fits, values, rss_cur):
        """The look-ahead's joint fit when a pair passes, else None (its refused step is logged). Once
        per selection, where the greedy search first stalls: on top of selected effects every pair's
        replays carry theirs (with a coast, minutes on a 100-row staircase)."""
        nonlocal looked
        if looked or not (look_ahead and rss_cur > FAR * floor_rss and len(values) + 2 <= max_effects):
            return None
        looked = True
        say(f"round {len(rounds)}, looking ahead: the round's best three each paired with every candidate")
        jf, la_fits, la_steps, la_alike = _look_ahead(
            values, round_fits[:3], cands, residual_of_vals, rss_cur, n, floor_rss, sigma, alpha, effective_n
        )
        steps.extend(la_steps)
        if jf is None:
            return None
        rounds.append(la_fits)
        ambiguous.extend(la_alike)
        return jf

    values: dict = {}
    rss_cur = float(res0 @ res0)
    res_cur = res0
    rounds, ambiguous, steps = [], [], []
    floor_rss = n * sigma**2
    why = ""
    status = ""
    order = list(cands)
    rule = ranking_rule(cands)
    q95 = chi2.ppf(0.95, 1)
    while len(values) < max_effects:
        if np.sqrt(rss_cur / n) <= gate * sigma:
            rms = np.sqrt(rss_cur / n)
            why = f"the residual is at the noise floor (RMS {rms:.3g} <= {gate:g} x {sigma:.3g})"
            break
        taken = {c.plant_key or c.loop_key for c in values}
        pool = [c for c in order if (c.plant_key or c.loop_key) not in taken]
        if rounds:
            pool = pool[:n_follow]
        if not pool:
            why = "no candidate left"
            break
        n_eff_cur = effective_n(res_cur)
        say(f"round {len(rounds) + 1}: fitting {len(pool)} candidates on top of {len(values)} effect(s)")
        k = len(values) + 1
        fits = sorted(
            (
                fit_candidate(c, lambda v, c=c, vals=values: rss_of({**vals, c: v}), n, n_eff_cur, k=k)
                for c in pool
            ),
            key=lambda f: f.rss,
        )
        # the ones explaining about as much as the best are compared at the bottoms of their valleys,
        # not where their 1-D searches stopped (which decided the look-alikes by search precision)
        close = [f for f in fits if f.rss - fits[0].rss <= 0.1 * max(rss_cur - fits[0].rss, 1e-300)]
        if len(close) > 1:
            fits = sorted(
                (
                    polish(
                        f,
                        lambda v, c=f.candidate, vals=values: residual_of_vals({**vals, c: v}),
                        n_eff_cur,
                        k=k,
                    )
                    if f in close
                    else f
                    for f in fits
                ),
                key=lambda f: f.rss,
            )
        rounds.append(tuple(fits))
        order = [f.candidate for f in fits]
        # look-alikes: candidates within the 95 % LR quantile of the best (on the best's residual);
        # the record decides between them where their predictions part, else the ranking rule
        r_best = residual_of_vals({**values, fits[0].candidate: fits[0].value})
        n_eff_best = effective_n(r_best) if np.all(np.isfinite(r_best)) else 1.0
        # (and one that explains at least 90 % of what the best explains: on a residual with few
        # effective samples everything is within the quantile)
        gain = max(rss_cur - fits[0].rss, 1e-300)
        alike = [
            f
            for f in fits
            if lr_statistic(f.rss, fits[0].rss, n_eff_best) < q95
            and f.rss - fits[0].rss <= 0.1 * gain
            and not _at_nominal(f.candidate, f.value)
        ]
        best, pairs = _settle(alike or fits[:1], values, residual_of_vals, sigma, t_of, rule)
        if _at_nominal(best.candidate, best.value):
            jf = try_pair(fits, values, rss_cur)
            if jf is None:
                why = f"the best candidate, {best.effect}, fits at its no-effect value"
                break
            values, rss_cur, res_cur, status = dict(jf.values), jf.rss, jf.residual, jf.status
            continue
        jf = refit(
            list(values) + [best.candidate],
            {**values, best.candidate: best.value},
            residual_of_vals,
            intervals=False,
        )
        if jf.rss > best.rss:
            jf = replace(
                jf,
                values={**values, best.candidate: best.value},
                rss=best.rss,
                residual=residual_of_vals({**values, best.candidate: best.value}),
            )
        n_eff = effective_n(jf.residual)
        lr = lr_statistic(rss_cur, jf.rss, n_eff)
        drop = (rss_cur - jf.rss) / max(rss_cur - floor_rss, 1e-300)
        step = {
            "effect": best.candidate.key,
            "value": jf.values[best.candidate],
            "rss_before": rss_cur,
            "rss_after": jf.rss,
            "n_eff": n_eff,
            "lr": lr,
            "lr_threshold": chi2.ppf(1 - alpha, 1),
            "excess_explained": drop,
        }
        # far above the floor the residual is one smooth misfit with a handful of effective samples
        # (another effect still missing): a step explaining most of the excess is then judged on the
        # floor's own noise, and the backward pass checks it again once the residual is white
        dominant = rss_cur > FAR * floor_rss and drop >= DOMINANT
        if dominant and lr <= chi2.ppf(1 - alpha, 1):
            lr = _floor_lr(rss_cur, jf.rss, sigma, n_eff, n)
            step["lr_on_floor"] = lr
        failed = ""
        if lr <= chi2.ppf(1 - alpha, 1):
            failed = (
                f"the best further candidate, {best.effect}, is not significant "
                f"(LR {lr:.3g} on {n_eff:.0f} effective samples)"
            )
        elif drop < min_excess_drop:
            failed = (
                f"the best further candidate, {best.effect}, explains only {100 * drop:.0f} % of the "
                "residual above the noise floor"
            )
        if failed:
            step["accepted"] = False
            steps.append(step)
            # (the first's look-alikes of the refused single step are not carried: alone it explained little)
            jf = try_pair(fits, values, rss_cur)
            if jf is None:
                why = failed
                break
            values, rss_cur, res_cur, status = dict(jf.values), jf.rss, jf.residual, jf.status
            pair_keys = " + ".join(c.key for c in list(values)[-2:])
            say(f"  + {pair_keys} together (RMS {np.sqrt(rss_cur / n):.3g})")
            continue
        step["accepted"] = True
        steps.append(step)
        for other, extra in pairs:
            if other.effect == best.effect:
                continue
            lr_alt = lr_statistic(other.rss, best.rss, n_eff_best)
            ambiguous.append(
                Ambiguity(
                    (best.candidate.key, other.candidate.key),
                    lr_alt,
                    separating_experiment(base, best, other),
                    **extra,
                )
            )
        values = dict(jf.values)
        rss_cur, res_cur = jf.rss, jf.residual
        status = jf.status
        say(f"  + {best.candidate.key} = {values[best.candidate]:.4g} (RMS {np.sqrt(rss_cur / n):.3g})")
    else:
        why = f"at most {max_effects} effects"
    # backward pass: drop what the data does not need
    changed = True
    while changed and len(values) > 1:
        changed = False
        for c in list(values):
            rest = {k: v for k, v in values.items() if k is not c}
            jr = refit(list(rest), rest, residual_of_vals, intervals=False)
            n_eff = effective_n(res_cur)
            lr = lr_statistic(jr.rss, rss_cur, n_eff)
            # the forward pass's rule for a dominant step: while the residual is still one smooth
            # misfit far above the floor, an effect carrying most of the excess is judged on the floor
            if jr.rss > FAR * floor_rss and (jr.rss - rss_cur) >= DOMINANT * max(jr.rss - floor_rss, 1e-300):
                lr = max(lr, _floor_lr(jr.rss, rss_cur, sigma, n_eff, n))
            if lr <= chi2.ppf(1 - alpha, 1):
                steps.append({"effect": c.key, "dropped": True, "rss_without": jr.rss, "rss_with": rss_cur})
                values, rss_cur, res_cur = dict(jr.values), jr.rss, jr.residual
                changed = True
                break
    for c in [c for c, v in values.items() if _at_nominal(c, v)]:
        values.pop(c)
        steps.append({"effect": c.key, "dropped": True, "reason": "fitted at its no-effect value"})
    fits: list[Fit] = []
    if values:
        jf = refit(list(values), values, residual_of_vals)
        if jf.rss > rss_cur * (1 + 1e-9):
            jf = replace(jf, values=values, rss=rss_cur, residual=res_cur)
        values, rss_cur, res_cur = dict(jf.values), jf.rss, jf.residual
        status = jf.status
        for c, v in values.items():
            iv = jf.intervals.get(c)
            fits.append(
                Fit(
                    c,
                    v,
                    float(np.sqrt(rss_cur / n)),
                    rss_cur,
                    n,
                    bic(rss_cur, n, len(values)),
                    bool(min(Scale(c).to(v), 1 - Scale(c).to(v)) < 1e-3),
                    jf.n_evaluations,
                    "joint refit",
                    iv,
                )
            )
    keys = {c.key for c in values}
    ambiguous = [a for a in ambiguous if set(a.effects[0].split(" + ")) <= keys]
    return _Selection(
        values, tuple(fits), rss_cur, tuple(rounds), tuple(ambiguous), tuple(steps), why, status
    )


# fraction of the residual above the floor a look-ahead pair must explain: a search over pairs, from
# several starts each, finds mimics (the real micromouse staircase without its bridge supply: an
# amplifier saturation at 4.7 V and a 1.5x gain shape its coast-mode S-curve, 81 %, and leave 55x the
# floor); the right pair on the bench rig explains 93 to 99 %
LOOK_AHEAD_DROP = 0.9


# far above the floor (RSS over FAR x the floor's) the residual is one smooth misfit with a handful of
# effective samples; a step explaining at least DOMINANT of the excess is then judged on the floor's noise
FAR, DOMINANT = 9.0, 0.5


def _floor_lr(rss0: float, rss1: float, sigma: float, n_eff: float, n: int) -> float:
    """The LR statistic of a step from ``rss0`` to ``rss1`` judged on the floor's noise ``sigma``."""
    return (rss0 - rss1) / max(sigma**2, 1e-300) * n_eff / n


def _look_ahead(values, firsts, pool, residual_of_vals, rss_cur, n, floor_rss, sigma, alpha, effective_n):
    """Two effects that only explain the record together (a PWM bridge's coast makes a friction dead
    band's S-curve; neither alone fits): each of ``firsts`` (the round's best single fits, the step
    refused) and every other candidate of ``pool`` refitted jointly from a few starts across the
    other's range (their valley is not where either 1-D fit stopped), the best pair tested as one
    two-parameter step (the dominant-step rule on the floor, both effects away from their no-effect
    values, and at least :data:`LOOK_AHEAD_DROP` of the excess explained).

    Returns ``(joint fit or None, the look-ahead's fits, its steps, its look-alikes)``: a runner-up
    pair of other effects within the 95 % LR quantile (2 degrees of freedom) that explains at least
    90 % of what the best pair explains is reported as ambiguous with it.
    """
    taken = {c.plant_key or c.loop_key for c in values}
    k = len(values) + 2
    fits, joint = [], {}
    for f1 in firsts:
        first = f1.candidate
        prov = {**values, first: f1.value}
        for c in pool:
            key = frozenset((first, c))
            clash = (c.plant_key or c.loop_key) in taken | {first.plant_key or first.loop_key}
            if c is first or key in joint or clash:
                continue
            sc = Scale(c)
            best = None
            for q in (0.3, 0.6, 0.95):
                jf = refit(
                    list(prov) + [c],
                    {**prov, c: sc.back(q)},
                    residual_of_vals,
                    max_nfev=10 * k,
                    intervals=False,
                )
                if best is None or jf.rss < best.rss:
                    best = jf
            joint[key] = (first, c, best)
            how = f"joint with {first.key} = {best.values[first]:.4g}"
            fits.append(
                Fit(
                    c,
                    best.values[c],
                    float(np.sqrt(best.rss / n)),
                    best.rss,
                    n,
                    bic(best.rss, n, k),
                    False,
                    best.n_evaluations,
                    how,
                )
            )
    fits = tuple(sorted(fits, key=lambda f: f.rss))
    ok = sorted(
        (
            (first, c, jf)
            for first, c, jf in joint.values()
            if not (_at_nominal(first, jf.values[first]) or _at_nominal(c, jf.values[c]))
        ),
        key=lambda p: p[2].rss,
    )
    if not ok:
        return None, fits, [], []
    first, second, start = ok[0]
    # found together, neither came first: named in the ranking rule's order (the more common cause first)
    first, second = sorted((first, second), key=lambda c: c.preference)
    order = [*values, first, second]
    jf = refit(order, {c: start.values[c] for c in order}, residual_of_vals, intervals=False)
    if jf.rss > start.rss:
        jf = replace(start, values={c: start.values[c] for c in order})
    n_eff = effective_n(jf.residual)
    drop = (rss_cur - jf.rss) / max(rss_cur - floor_rss, 1e-300)
    lr = lr_statistic(rss_cur, jf.rss, n_eff)
    threshold = chi2.ppf(1 - alpha, 2)
    step = {
        "effect": f"{first.key} + {second.key}",
        "value": [jf.values[first], jf.values[second]],
        "rss_before": rss_cur,
        "rss_after": jf.rss,
        "n_eff": n_eff,
        "lr": lr,
        "lr_threshold": threshold,
        "excess_explained": drop,
        "look_ahead": True,
    }
    if drop >= DOMINANT and lr <= threshold:
        lr = step["lr_on_floor"] = _floor_lr(rss_cur, jf.rss, sigma, n_eff, n)
    # a wider search than one step has a higher bar: the pair must carry nearly all of the excess, where
    # the dominant single step needs half
    step["accepted"] = bool(lr > threshold and drop >= LOOK_AHEAD_DROP)
    if not step["accepted"] or any(_at_nominal(c, jf.values[c]) for c in (first, second)):
        step["accepted"] = False
        return None, fits, [step], []
    alike = []
    runner_up = next(((a, b, o) for a, b, o in ok[1:] if {a.key, b.key} != {first.key, second.key}), None)
    if runner_up is not None:
        a, b, other = runner_up
        lr_alt = lr_statistic(other.rss, jf.rss, n_eff)
        if lr_alt < chi2.ppf(0.95, 2) and other.rss - jf.rss <= 0.1 * max(rss_cur - jf.rss, 1e-300):
            alike.append(
                Ambiguity(
                    (f"{first.key} + {second.key}", f"{a.key} + {b.key}"),
                    lr_alt,
                    "a record whose replays under the two pairs differ by more than the floor "
                    "(another command sweep)",
                    "named by the lower residual",
                    decided_by="lower residual",
                )
            )
    return jf, fits, [step], alike


def _settle(alike, values, residual_of_vals, sigma, t_of, rule):
    """The look-alike to name (the lowest in the ranking rule) and, for each other one, the fields of
    its :class:`Ambiguity`: where the two fitted models' outputs part by more than twice the floor
    (none: the record holds no sample that could tell them apart)."""
    best = min(alike, key=lambda f: (f.candidate.preference, f.rss))
    if len(alike) == 1:
        return best, []
    r0 = residual_of_vals({**values, best.candidate: best.value})
    pairs = []
    for other in alike:
        if other is best:
            continue
        r1 = residual_of_vals({**values, other.candidate: other.value})
        part = (
            np.flatnonzero(np.abs(r1 - r0) > 2 * sigma) if np.all(np.isfinite(r1 - r0)) else np.zeros(0, int)
        )
        tt = t_of(part) if part.size else None
        where = (float(tt[0]), float(tt[-1])) if part.size else None
        pairs.append((other, {"rule": rule, "n_parting": int(part.size), "where": where}))
    return best, pairs


def _at_nominal(c: Candidate, v: float) -> bool:
    s = Scale(c)
    return abs(s.to(v) - s.to(c.nominal)) < 0.01


def _unexplained(rms1, sigma, gate, best, fits) -> str:
    """What a search that stopped above the floor did not show, and what to try (empty at the floor)."""
    if not (np.isfinite(rms1) and rms1 > gate * sigma):
        return ""
    out = f"; unexplained: the replay stays {rms1 / max(sigma, 1e-300):.3g} x the floor {sigma:.3g} away"
    if best is not None and np.isfinite(best.rms) and not any(f.candidate is best.candidate for f in fits):
        fit = f"{best.effect} {best.parameter} = {best.value:.4g}"
        out += f" (best further candidate reached RMS {best.rms:.3g}: {fit})"
    return out + (
        ", so the record holds an effect none of the candidates describes, or a nominal parameter "
        "far off: this is a search result, not a proof of no effect; check the nominal gains and "
        "time constants against the record, or add the effect (see the README's extending section)"
    )


def _verdict(fits, why, rms0, rms1, sigma, ambiguous, *, gate=float("inf"), best=None) -> str:
    if not fits:
        why = why or "no candidate effect improves the fit significantly"
        return f"none found: {why} (RMS {rms0:.3g})" + _unexplained(rms1, sigma, gate, best, fits)
    parts = []
    for f in fits:
        iv = f" [{f.interval[0]:.4g}, {f.interval[1]:.4g}]" if f.interval else ""
        parts.append(f"{f.effect} ({f.where}) {f.parameter} = {f.value:.4g}{iv} {f.unit}")
    out = "missing: " + "; ".join(parts) + f" (RMS {rms0:.3g} -> {rms1:.3g}, floor {sigma:.3g})"
    for a in ambiguous:
        part = "the two fits part nowhere in this record"
        if a.n_parting:
            w0, w1 = a.where
            part = f"they part by over twice the floor on {a.n_parting} samples, {w0:.3g}-{w1:.3g} s"
        out += (
            f"; ambiguous between {' and '.join(a.effects)} ({a.effects[0]} {a.rule.split(' (')[0]}; "
            f"{part}): to separate them, {a.separate_by}"
        )
    if ambiguous:
        out += f" [{ambiguous[0].rule}]"
    return out + _unexplained(rms1, sigma, gate, best, fits)
