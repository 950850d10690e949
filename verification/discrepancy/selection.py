"""Which candidate effects a residual needs: stepwise selection with joint refits, a look-ahead over pairs.

:class:`StepwiseSelection` searches the candidates of one residual (a plant replay's sample-by-sample
misfit, or the scaled feature differences of closed-loop statistics): forward steps add the best
candidate fitted on top of the selected ones and refit all jointly, gated by a likelihood-ratio test
on the effective sample size of the coloured residual and by the share of the excess over the floor
it explains; where the greedy search stalls far above the floor, one look-ahead tries pairs; a
backward step drops any effect whose removal the data does not object to, and no effect is kept at
its no-effect value. Look-alikes the record cannot separate are named by :func:`ranking_rule`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from servosynth.verification.discrepancy.effects import Candidate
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
from servosynth.verification.discrepancy.result import Ambiguity
from servosynth.verification.discrepancy.separate import separating_experiment

# fraction of the residual above the floor a look-ahead pair must explain: a search over pairs, from
# several starts each, finds mimics (the real micromouse staircase without its bridge supply: an
# amplifier saturation at 4.7 V and a 1.5x gain shape its coast-mode S-curve, 81 %, and leave 55x the
# floor); the right pair on the bench rig explains 93 to 99 %
LOOK_AHEAD_DROP = 0.9


# far above the floor (RSS over FAR x the floor's) the residual is one smooth misfit with a handful of
# effective samples; a step explaining at least DOMINANT of the excess is then judged on the floor's noise
FAR, DOMINANT = 9.0, 0.5


def ranking_rule(cands) -> str:
    """The order in which look-alikes the record cannot separate are named (each candidate's
    ``preference``: the more common physical cause first), as the output states it."""
    by = {}
    for c in cands:
        by.setdefault(c.preference, set()).add(c.effect)
    order = " > ".join(" = ".join(sorted(by[k])) for k in sorted(by))
    return f"named by the ranking rule (the more common physical cause first): {order}"


def _floor_lr(rss0: float, rss1: float, sigma: float, n_eff: float, n: int) -> float:
    """The LR statistic of a step from ``rss0`` to ``rss1`` judged on the floor's noise ``sigma``."""
    return (rss0 - rss1) / max(sigma**2, 1e-300) * n_eff / n


def _at_nominal(c: Candidate, v: float) -> bool:
    s = Scale(c)
    return abs(s.to(v) - s.to(c.nominal)) < 0.01


@dataclass(frozen=True)
class Selection:
    """What :meth:`StepwiseSelection.run` found.

    ``values``: the selected candidates and their jointly refitted values; ``fits`` one
    :class:`~servosynth.verification.discrepancy.fit.Fit` per selected effect (with its interval);
    ``rss`` the residual sum of squares there; ``rounds`` the fits of every forward round (and of
    the look-ahead); ``ambiguous`` the look-alikes of the selected effects; ``steps`` every
    accepted, refused and dropped step in order (the JSON's ``steps``); ``why_stopped`` why the
    forward search ended; ``refit_status`` the last joint refit's status.
    """

    values: dict
    fits: tuple[Fit, ...]
    rss: float
    rounds: tuple[tuple[Fit, ...], ...]
    ambiguous: tuple[Ambiguity, ...]
    steps: tuple[dict, ...]
    why_stopped: str
    refit_status: str


class StepwiseSelection:
    """The search for the effects one residual needs, as named steps over its running state.

    Parameters
    ----------
    base
        The model the candidates change (for the experiment that separates two look-alikes).
    cands : list of Candidate
        The candidate effects.
    residual_of_vals : callable
        ``residual_of_vals({candidate: value, ...})``: the residual with those effects applied.
    res0 : ndarray
        The residual of ``base``.
    n : int
        Samples of the residual.
    sigma : float
        Its floor (the noise a perfect model leaves), in the residual's units.
    gate : float
        The search stops once the RMS is at most ``gate`` times the floor.
    alpha, min_excess_drop
        Level of the likelihood-ratio test; smallest fraction of the residual variance above the
        floor that a new effect must explain.
    max_effects, n_follow
        At most this many effects; after the first round only the ``n_follow`` best-ranked
        remaining candidates are refitted.
    say : callable
        Called with a one-line progress message.
    white : bool
        The residual's entries are independent (e.g. scaled feature differences): its effective
        sample size is its size.
    t_of : callable, optional
        Maps residual indices to times, s (where two look-alikes part).
    look_ahead : bool
        Try pairs once when no single step passes far above the floor (:meth:`look_ahead`).
    """

    def __init__(
        self,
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
    ):
        self.base, self.cands, self.residual_of_vals = base, cands, residual_of_vals
        self.n, self.sigma = n, sigma
        self.gate, self.alpha, self.min_excess_drop = gate, alpha, min_excess_drop
        self.max_effects, self.n_follow, self.say = max_effects, n_follow, say
        self.t_of = t_of or (lambda idx: np.asarray(idx, float))
        self.effective_n = (lambda r: float(np.size(r))) if white else _effective_n
        self.pairs_allowed = look_ahead
        self.floor_rss = n * sigma**2
        self.rule = ranking_rule(cands)
        self.lr_threshold = chi2.ppf(1 - alpha, 1)
        # the running state: selected effects and their residual, and what the steps logged
        self.values: dict = {}
        self.rss = float(res0 @ res0)
        self.residual = res0
        self.status = ""
        self.order = list(cands)
        self.rounds: list[tuple[Fit, ...]] = []
        self.ambiguous: list[Ambiguity] = []
        self.steps: list[dict] = []
        self.looked = False

    def rss_of(self, vals) -> float:
        r = self.residual_of_vals(vals)
        return float(r @ r) if np.all(np.isfinite(r)) else float("inf")

    def run(self) -> Selection:
        """Forward steps until one stops the search, then backward steps, the no-effect check and
        the final joint refit with intervals."""
        why = self.forward()
        self.backward()
        self.drop_no_effect()
        fits = self.refit_selected()
        keys = {c.key for c in self.values}
        ambiguous = [a for a in self.ambiguous if set(a.effects[0].split(" + ")) <= keys]
        return Selection(
            self.values,
            tuple(fits),
            self.rss,
            tuple(self.rounds),
            tuple(ambiguous),
            tuple(self.steps),
            why,
            self.status,
        )

    # -- forward ------------------------------------------------------------------------------------
    def forward(self) -> str:
        """Forward steps up to ``max_effects``; returns why the search stopped."""
        while len(self.values) < self.max_effects:
            why = self.forward_step()
            if why:
                return why
        return f"at most {self.max_effects} effects"

    def forward_step(self) -> str:
        """One round: every remaining candidate fitted on top of the selected ones, the best (or
        the look-alike the ranking rule names) refitted jointly with them and tested. Returns why
        the search stops, or "" to go on."""
        n, sigma = self.n, self.sigma
        if np.sqrt(self.rss / n) <= self.gate * sigma:
            rms = np.sqrt(self.rss / n)
            return f"the residual is at the noise floor (RMS {rms:.3g} <= {self.gate:g} x {sigma:.3g})"
        taken = {c.plant_key or c.loop_key for c in self.values}
        pool = [c for c in self.order if (c.plant_key or c.loop_key) not in taken]
        if self.rounds:
            pool = pool[: self.n_follow]
        if not pool:
            return "no candidate left"
        fits = self.fit_round(pool)
        self.rounds.append(fits)
        self.order = [f.candidate for f in fits]
        best, pairs, n_eff_best = self.name_best(fits)
        if _at_nominal(best.candidate, best.value):
            why = f"the best candidate, {best.effect}, fits at its no-effect value"
            return self.pair_or_stop(fits, why, announce=False)
        jf, step, lr, n_eff, drop = self.test_step(best)
        failed = ""
        if lr <= self.lr_threshold:
            failed = (
                f"the best further candidate, {best.effect}, is not significant "
                f"(LR {lr:.3g} on {n_eff:.0f} effective samples)"
            )
        elif drop < self.min_excess_drop:
            failed = (
                f"the best further candidate, {best.effect}, explains only {100 * drop:.0f} % of the "
                "residual above the noise floor"
            )
        if failed:
            step["accepted"] = False
            self.steps.append(step)
            # (the first's look-alikes of the refused single step are not carried: alone it explained little)
            return self.pair_or_stop(fits, failed, announce=True)
        step["accepted"] = True
        self.steps.append(step)
        self.accept(best, jf, pairs, n_eff_best)
        return ""

    def fit_round(self, pool) -> tuple[Fit, ...]:
        """Each candidate of ``pool`` fitted on top of the selected effects, best first."""
        values = self.values
        n_eff_cur = self.effective_n(self.residual)
        self.say(
            f"round {len(self.rounds) + 1}: fitting {len(pool)} candidates on top of {len(values)} effect(s)"
        )
        k = len(values) + 1
        fits = sorted(
            (
                fit_candidate(
                    c, lambda v, c=c, vals=values: self.rss_of({**vals, c: v}), self.n, n_eff_cur, k=k
                )
                for c in pool
            ),
            key=lambda f: f.rss,
        )
        # the ones explaining about as much as the best are compared at the bottoms of their valleys,
        # not where their 1-D searches stopped (which decided the look-alikes by search precision)
        close = [f for f in fits if f.rss - fits[0].rss <= 0.1 * max(self.rss - fits[0].rss, 1e-300)]
        if len(close) > 1:
            fits = sorted(
                (
                    polish(
                        f,
                        lambda v, c=f.candidate, vals=values: self.residual_of_vals({**vals, c: v}),
                        n_eff_cur,
                        k=k,
                    )
                    if f in close
                    else f
                    for f in fits
                ),
                key=lambda f: f.rss,
            )
        return tuple(fits)

    def name_best(self, fits):
        """The fit to step with and its look-alikes: ``(best, [(other, Ambiguity fields), ...],
        effective samples of the best's residual)``."""
        # look-alikes: candidates within the 95 % LR quantile of the best (on the best's residual);
        # the record decides between them where their predictions part, else the ranking rule
        r_best = self.residual_of_vals({**self.values, fits[0].candidate: fits[0].value})
        n_eff_best = self.effective_n(r_best) if np.all(np.isfinite(r_best)) else 1.0
        # (and one that explains at least 90 % of what the best explains: on a residual with few
        # effective samples everything is within the quantile)
        gain = max(self.rss - fits[0].rss, 1e-300)
        q95 = chi2.ppf(0.95, 1)
        alike = [
            f
            for f in fits
            if lr_statistic(f.rss, fits[0].rss, n_eff_best) < q95
            and f.rss - fits[0].rss <= 0.1 * gain
            and not _at_nominal(f.candidate, f.value)
        ]
        best, pairs = self.settle(alike or list(fits[:1]))
        return best, pairs, n_eff_best

    def settle(self, alike):
        """The look-alike to name (the lowest in the ranking rule) and, for each other one, the fields of
        its :class:`~servosynth.verification.discrepancy.result.Ambiguity`: where the two fitted models'
        outputs part by more than twice the floor (none: the record holds no sample that could tell
        them apart)."""
        best = min(alike, key=lambda f: (f.candidate.preference, f.rss))
        if len(alike) == 1:
            return best, []
        r0 = self.residual_of_vals({**self.values, best.candidate: best.value})
        pairs = []
        for other in alike:
            if other is best:
                continue
            r1 = self.residual_of_vals({**self.values, other.candidate: other.value})
            part = (
                np.flatnonzero(np.abs(r1 - r0) > 2 * self.sigma)
                if np.all(np.isfinite(r1 - r0))
                else np.zeros(0, int)
            )
            tt = self.t_of(part) if part.size else None
            where = (float(tt[0]), float(tt[-1])) if part.size else None
            pairs.append((other, {"rule": self.rule, "n_parting": int(part.size), "where": where}))
        return best, pairs

    def test_step(self, best: Fit):
        """``best`` refitted jointly with the selected effects and its step's statistics:
        ``(joint fit, step record, LR, effective samples, fraction of the excess explained)``."""
        values, rss_cur = self.values, self.rss
        jf = refit(
            list(values) + [best.candidate],
            {**values, best.candidate: best.value},
            self.residual_of_vals,
            intervals=False,
        )
        if jf.rss > best.rss:
            jf = replace(
                jf,
                values={**values, best.candidate: best.value},
                rss=best.rss,
                residual=self.residual_of_vals({**values, best.candidate: best.value}),
            )
        n_eff = self.effective_n(jf.residual)
        lr = lr_statistic(rss_cur, jf.rss, n_eff)
        drop = (rss_cur - jf.rss) / max(rss_cur - self.floor_rss, 1e-300)
        step = {
            "effect": best.candidate.key,
            "value": jf.values[best.candidate],
            "rss_before": rss_cur,
            "rss_after": jf.rss,
            "n_eff": n_eff,
            "lr": lr,
            "lr_threshold": self.lr_threshold,
            "excess_explained": drop,
        }
        # far above the floor the residual is one smooth misfit with a handful of effective samples
        # (another effect still missing): a step explaining most of the excess is then judged on the
        # floor's own noise, and the backward pass checks it again once the residual is white
        dominant = rss_cur > FAR * self.floor_rss and drop >= DOMINANT
        if dominant and lr <= self.lr_threshold:
            lr = _floor_lr(rss_cur, jf.rss, self.sigma, n_eff, self.n)
            step["lr_on_floor"] = lr
        return jf, step, lr, n_eff, drop

    def accept(self, best: Fit, jf, pairs, n_eff_best) -> None:
        """Take the step: the joint fit becomes the state, and ``best``'s look-alikes are recorded."""
        for other, extra in pairs:
            if other.effect == best.effect:
                continue
            lr_alt = lr_statistic(other.rss, best.rss, n_eff_best)
            self.ambiguous.append(
                Ambiguity(
                    (best.candidate.key, other.candidate.key),
                    lr_alt,
                    separating_experiment(self.base, best, other),
                    **extra,
                )
            )
        self.values = dict(jf.values)
        self.rss, self.residual = jf.rss, jf.residual
        self.status = jf.status
        rms = np.sqrt(self.rss / self.n)
        self.say(f"  + {best.candidate.key} = {self.values[best.candidate]:.4g} (RMS {rms:.3g})")

    # -- look-ahead ---------------------------------------------------------------------------------
    def pair_or_stop(self, fits, why: str, *, announce: bool) -> str:
        """Where a single step cannot go on: a look-ahead pair becomes the state (""), else ``why``."""
        jf = self.try_pair(fits)
        if jf is None:
            return why
        self.values, self.rss, self.residual, self.status = dict(jf.values), jf.rss, jf.residual, jf.status
        if announce:
            pair_keys = " + ".join(c.key for c in list(self.values)[-2:])
            self.say(f"  + {pair_keys} together (RMS {np.sqrt(self.rss / self.n):.3g})")
        return ""

    def try_pair(self, round_fits):
        """The look-ahead's joint fit when a pair passes, else None (its refused step is logged). Once
        per selection, where the greedy search first stalls: on top of selected effects every pair's
        replays carry theirs (with a coast, minutes on a 100-row staircase)."""
        far = self.rss > FAR * self.floor_rss
        if self.looked or not (self.pairs_allowed and far and len(self.values) + 2 <= self.max_effects):
            return None
        self.looked = True
        self.say(
            f"round {len(self.rounds)}, looking ahead: "
            "the round's best three each paired with every candidate"
        )
        jf, la_fits, la_steps, la_alike = self.look_ahead(round_fits[:3])
        self.steps.extend(la_steps)
        if jf is None:
            return None
        self.rounds.append(la_fits)
        self.ambiguous.extend(la_alike)
        return jf

    def look_ahead(self, firsts):
        """Two effects that only explain the record together (a PWM bridge's coast makes a friction dead
        band's S-curve; neither alone fits): each of ``firsts`` (the round's best single fits, the step
        refused) and every other candidate refitted jointly from a few starts across the other's range
        (their valley is not where either 1-D fit stopped), the best pair tested as one two-parameter
        step (the dominant-step rule on the floor, both effects away from their no-effect values, and
        at least :data:`LOOK_AHEAD_DROP` of the excess explained).

        Returns ``(joint fit or None, the look-ahead's fits, its steps, its look-alikes)``: a runner-up
        pair of other effects within the 95 % LR quantile (2 degrees of freedom) that explains at least
        90 % of what the best pair explains is reported as ambiguous with it.
        """
        values, rss_cur, n = self.values, self.rss, self.n
        residual_of_vals = self.residual_of_vals
        taken = {c.plant_key or c.loop_key for c in values}
        k = len(values) + 2
        fits, joint = [], {}
        for f1 in firsts:
            first = f1.candidate
            prov = {**values, first: f1.value}
            for c in self.cands:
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
        n_eff = self.effective_n(jf.residual)
        drop = (rss_cur - jf.rss) / max(rss_cur - self.floor_rss, 1e-300)
        lr = lr_statistic(rss_cur, jf.rss, n_eff)
        threshold = chi2.ppf(1 - self.alpha, 2)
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
            lr = step["lr_on_floor"] = _floor_lr(rss_cur, jf.rss, self.sigma, n_eff, n)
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

    # -- backward -----------------------------------------------------------------------------------
    def backward(self) -> None:
        """Backward steps: drop, one at a time, any selected effect the data does not need."""
        changed = True
        while changed and len(self.values) > 1:
            changed = False
            for c in list(self.values):
                if self.backward_step(c):
                    changed = True
                    break

    def backward_step(self, c: Candidate) -> bool:
        """Drop ``c`` (and refit the rest) when the LR test does not object; whether it was dropped."""
        rest = {k: v for k, v in self.values.items() if k is not c}
        jr = refit(list(rest), rest, self.residual_of_vals, intervals=False)
        n_eff = self.effective_n(self.residual)
        lr = lr_statistic(jr.rss, self.rss, n_eff)
        # the forward pass's rule for a dominant step: while the residual is still one smooth
        # misfit far above the floor, an effect carrying most of the excess is judged on the floor
        excess = max(jr.rss - self.floor_rss, 1e-300)
        if jr.rss > FAR * self.floor_rss and (jr.rss - self.rss) >= DOMINANT * excess:
            lr = max(lr, _floor_lr(jr.rss, self.rss, self.sigma, n_eff, self.n))
        if not lr <= self.lr_threshold:  # (a NaN statistic keeps the effect)
            return False
        self.steps.append({"effect": c.key, "dropped": True, "rss_without": jr.rss, "rss_with": self.rss})
        self.values, self.rss, self.residual = dict(jr.values), jr.rss, jr.residual
        return True

    def drop_no_effect(self) -> None:
        """No effect is kept at its no-effect value."""
        for c in [c for c, v in self.values.items() if _at_nominal(c, v)]:
            self.values.pop(c)
            self.steps.append({"effect": c.key, "dropped": True, "reason": "fitted at its no-effect value"})

    def refit_selected(self) -> list[Fit]:
        """The selected effects refitted jointly with their intervals, one :class:`Fit` each."""
        fits: list[Fit] = []
        if not self.values:
            return fits
        jf = refit(list(self.values), self.values, self.residual_of_vals)
        if jf.rss > self.rss * (1 + 1e-9):
            jf = replace(jf, values=self.values, rss=self.rss, residual=self.residual)
        self.values, self.rss, self.residual = dict(jf.values), jf.rss, jf.residual
        self.status = jf.status
        n, rss = self.n, self.rss
        for c, v in self.values.items():
            iv = jf.intervals.get(c)
            fits.append(
                Fit(
                    c,
                    v,
                    float(np.sqrt(rss / n)),
                    rss,
                    n,
                    bic(rss, n, len(self.values)),
                    bool(min(Scale(c).to(v), 1 - Scale(c).to(v)) < 1e-3),
                    jf.n_evaluations,
                    "joint refit",
                    iv,
                )
            )
        return fits
