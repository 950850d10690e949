"""The result of a diagnosis: the effects named, the look-alikes the record cannot separate, the verdict."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from servosynth.verification.discrepancy import command as _cmd
from servosynth.verification.discrepancy import residual as _res
from servosynth.verification.discrepancy.fit import Fit
from servosynth.verification.discrepancy.model import Model


@dataclass(frozen=True)
class Ambiguity:
    """Two look-alike candidates the record cannot separate: ``effects`` = (named, other).

    ``lr``: likelihood-ratio statistic between the two fits on the whole record (below the 95 %
    quantile). The named one is chosen by ``rule``
    (:func:`~servosynth.verification.discrepancy.selection.ranking_rule`), not by the data.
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
    """Result of :func:`~servosynth.verification.discrepancy.workflow.diagnose`.

    ``t`` are the comparison instants (s from the record start), ``y_data`` the measurement there,
    ``y_before``/``y_after`` the nominal and updated models' replays. ``missing_effects`` are the
    named effects, each with its interval and the replay that found it (empty: ``none``);
    ``candidates`` every first-round fit sorted by score, ``rounds`` the fits of every round of the
    forward selection (``second_round`` is ``rounds[1]``). ``model`` is the updated model.
    ``ambiguous``: look-alikes of a named effect the record cannot separate (the one named is the
    first in :func:`~servosynth.verification.discrepancy.selection.ranking_rule`, and each entry
    says so). ``explained``: the updated replay is within ``gate`` times the replay floor (False:
    the verdict says what the search reached and that the record holds more than the candidates
    describe).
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


def unexplained_part(rms1, sigma, gate, best, fits) -> str:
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


def verdict_of(fits, why, rms0, rms1, sigma, ambiguous, *, gate=float("inf"), best=None) -> str:
    """The verdict in words: the named effects with their intervals and the RMS before and after
    (against the floor ``sigma``), each look-alike pair and how to separate it, and what stays
    unexplained above ``gate`` times the floor; else why nothing was named (``why``)."""
    if not fits:
        why = why or "no candidate effect improves the fit significantly"
        return f"none found: {why} (RMS {rms0:.3g})" + unexplained_part(rms1, sigma, gate, best, fits)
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
    return out + unexplained_part(rms1, sigma, gate, best, fits)
