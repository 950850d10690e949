"""``servosynth diagnose``: replay a measured run on the spec's model, name the missing effects, write
the diagnosis JSON, an updated spec (a new file, comments kept) and a self-contained HTML report
(through the report writer, :mod:`servosynth.report`).

The work is :func:`servosynth.verification.discrepancy.diagnose`; this module loads and checks the
inputs, maps the spec to the workflow's model and back, and renders the outputs.
"""

from __future__ import annotations

import io
import json
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from servosynth import __version__
from servosynth.errors import InputError
from servosynth.io import check_output_path, write_atomic, write_json


def load_data(path):
    """The run CSV, or InputError naming the file and the problem."""
    from servosynth.verification.discrepancy.data import DataError, load_csv

    try:
        return load_csv(path)
    except DataError as exc:
        raise InputError(str(path), exc.problem) from None


def check_data(data, sample_time: float, path) -> None:
    """The record against the controller's sample time (s), before anything is simulated."""
    from servosynth.verification.discrepancy.data import DataError, check_record

    try:
        check_record(data, float(sample_time))
    except DataError as exc:
        raise InputError(str(path), exc.problem) from None


def controller_for(spec, design):
    """The sampled-data controller of ``design`` (:func:`servosynth.io.load_design`; None: none)."""
    from servosynth import methods

    if design is None:
        return None
    controller = methods.get(spec.method.kind).controller(spec, design)
    if controller is None:
        raise InputError("spec", f"method {spec.method.kind!r} has no sampled-data controller to replay")
    return controller


def run(spec, design, data, **options):
    """Diagnose ``data`` against ``spec`` with the controller of ``design`` (a Design or Gains; None
    for a record with the logged command)."""
    from servosynth.verification.discrepancy import DataError, diagnose

    controller = controller_for(spec, design)
    if controller is None and data.u is None:
        raise InputError(getattr(data, "source", "data"), "a record without a column 'u' needs --gains")
    try:
        return diagnose(spec, controller, data, **options)
    except DataError as exc:
        raise InputError(getattr(data, "source", "data"), exc.problem) from None
    except ValueError as exc:  # e.g. a plant model the workflow cannot replay
        raise InputError("spec", str(exc)) from None


def _spec_paths(spec_data: dict, diagnosis) -> dict:
    """``{candidate key: (path in the spec, value)}`` of every named effect."""
    out = {}
    for f in diagnosis.missing_effects:
        c = f.candidate
        if c.loop_key is not None:
            out[c.key] = (("verification", c.loop_key), f.value)
        else:
            out[c.key] = (("plant",), f.value)
    return out


def updated_spec_text(spec_text: str, spec, diagnosis, source: str) -> str:
    """The input spec with the diagnosed effects written in, comments and layout kept (ruamel.yaml
    round trip); each changed value carries its fitted interval as a comment."""
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    y = YAML()
    y.preserve_quotes = True
    y.width = 4096  # a re-emitted flow matrix stays one line rather than breaking mid-row
    doc = y.load(spec_text)
    nom, new = diagnosis.nominal, diagnosis.model
    old_plant = nom.plant.spec_data()
    new_plant = new.plant.spec_data()
    notes = {}
    for f in diagnosis.missing_effects:
        iv = f" (95 % interval {f.interval[0]:.4g} to {f.interval[1]:.4g})" if f.interval else ""
        notes[f.candidate.plant_key or f.candidate.loop_key] = (
            f"diagnose: {f.effect} {f.value:.5g}{iv} {f.unit}, found by the {f.found_by}"
        )

    def flow(v):
        if isinstance(v, list):
            seq = CommentedSeq(flow(x) for x in v)
            if not any(isinstance(x, dict) for x in v):
                seq.fa.set_flow_style()
            return seq
        if isinstance(v, dict):
            m = CommentedMap()
            for k, x in v.items():
                m[k] = flow(x)
            return m
        return v

    def update(node, old, cur, path):
        for k, v in cur.items():
            if k in old and old[k] == v:
                continue
            if isinstance(v, dict) and isinstance(old.get(k), dict) and isinstance(node.get(k), dict):
                update(node[k], old[k], v, path + (k,))
            elif (
                isinstance(v, list)
                and isinstance(old.get(k), list)
                and len(v) == len(old[k])
                and all(isinstance(x, dict) for x in v)
                and isinstance(node.get(k), list)
            ):
                for i, (a, b) in enumerate(zip(old[k], v, strict=True)):
                    if a != b:
                        update(node[k][i], a, b, path + (k, i))
            else:
                node[k] = flow(_round(v))
                note = notes.get(".".join(str(p) for p in path[1:] + (k,))) or notes.get(str(k))
                if note is None and isinstance(v, list):
                    note = "diagnose: rewritten for " + ", ".join(
                        f"{p} = {x:.4g}" for p, x in _fitted(diagnosis, plant_only=True).items()
                    )
                if note and isinstance(node, CommentedMap):
                    node.yaml_add_eol_comment(note, k)

    if old_plant != new_plant:
        update(doc["plant"], old_plant, new_plant, ("plant",))
    from servosynth.verification.discrepancy.model import LOOP_KEYS

    unrepresented = []
    for k in set(new.loop) | set(nom.loop):
        a, b = nom.loop.get(k), new.loop.get(k)
        if a == b:
            continue
        if k not in LOOP_KEYS:
            unrepresented.append(f"{k} = {b}")
            continue
        ver = doc.get("verification")
        if ver is None:
            ver = doc["verification"] = CommentedMap()
        ver[k] = None if b is None else _round(b)
        if k in notes:
            ver.yaml_add_eol_comment(notes[k], k)
    head = [
        f"Updated by servosynth diagnose from {source}",
        diagnosis.verdict,
        f"residual RMS {diagnosis.rms_before:.4g} -> {diagnosis.rms_after:.4g} (noise floor "
        f"{diagnosis.noise_floor:.4g})",
    ]
    head += [f"not representable in a spec (no field): {u}" for u in unrepresented]
    buf = io.StringIO()
    y.dump(doc, buf)  # the input's own leading comments stay, below ours
    return "".join(f"# {h}\n" for h in head) + buf.getvalue()


def _lr_cell(st: dict) -> str:
    """A step's likelihood-ratio statistic against its threshold, saying when it was judged on the floor."""
    if "lr" not in st:
        return st.get("reason", "")
    if "lr_on_floor" in st:  # a dominant step far above the floor (the residual's own LR is shown too)
        on = f"{st['lr_on_floor']:.3g} on the floor's noise, {st['lr']:.3g} on the residual's"
        return f"{on} (threshold {st['lr_threshold']:.3g})"
    return f"{st['lr']:.3g} (threshold {st['lr_threshold']:.3g})"


def _round(v):
    """A fitted number as written into a spec: 6 significant digits (the intervals are wider)."""
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, list):
        return [_round(x) for x in v]
    if isinstance(v, dict):
        return {k: _round(x) for k, x in v.items()}
    return v


def _fitted(diagnosis, plant_only: bool = False) -> dict:
    return {
        f.candidate.key: f.value
        for f in diagnosis.missing_effects
        if not plant_only or f.candidate.plant_key is not None
    }


def _candidates_figure(diagnosis):
    import matplotlib.pyplot as plt

    c = list(diagnosis.candidates)
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(c) + 1.2))
    labels = [f"{f.effect} ({f.where})" for f in c]
    named = {f.candidate.key for f in diagnosis.missing_effects}
    ax.barh(range(len(c)), [f.rms for f in c], color=["C2" if f.candidate.key in named else "C0" for f in c])
    ax.axvline(diagnosis.rms_before, color="k", ls="--", lw=1, label="nominal")
    ax.axvline(diagnosis.noise_floor, color="grey", ls=":", lw=1, label="noise floor")
    ax.set_yticks(range(len(c)), labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("residual RMS after fitting the candidate (output units)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def diagnosis_report(diagnosis, *, spec_path, data_path, updated_spec, updated_text):
    """The diagnosis as a :class:`servosynth.report.Report` (sections of text, tables and figures)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from servosynth.blocks import Figure, Section, fig_png, fmt, table
    from servosynth.report import Report

    d = diagnosis
    named = {f.candidate.key for f in d.missing_effects}
    found = [
        (
            f.effect,
            f.where,
            f"{f.parameter} = {fmt(f.value)} {f.unit}",
            f"{fmt(f.interval[0])} to {fmt(f.interval[1])}" if f.interval else None,
            f.found_by,
            f.rms,
        )
        for f in d.missing_effects
    ]
    summary = [
        f"spec {spec_path}, data {data_path}, {d.replay} replay, {d.n_points} comparison points, "
        f"{d.n_simulations} simulations in {d.wall_time_s:.1f} s.",
        d.verdict,
        f"residual RMS {fmt(d.rms_before)} → {fmt(d.rms_after)}; noise floor (estimated from the data) "
        f"{fmt(d.noise_floor)}.",
        table(("effect", "where", "fitted", "95 % interval", "found by", "RMS after"), found)
        if found
        else "named effects: none",
    ]
    for a in d.ambiguous:
        summary.append(
            f"ambiguous between {' and '.join(a.effects)} (LR {a.lr:.2g}; {a.rule}; the two fits part on "
            f"{a.n_parting} samples): to separate them, {a.separate_by}"
        )
    summary += [f"warning: {w}" for w in d.warnings]
    cl = d.command.as_dict() if d.command else None
    cr = d.controller.as_dict() if d.controller else None
    split = [
        "command log: " + (json.dumps(cl) if cl else "none (no logged command)"),
        "controller replayed from the logged y and r: " + (json.dumps(cr) if cr else "not run"),
        "measurement chain: " + json.dumps(d.measurement, default=str),
    ]
    step_rows = [
        (
            st["effect"],
            "dropped"
            if st.get("dropped")
            else ("added" if st.get("accepted") else "refused")
            + (" together" if st.get("look_ahead") else ""),
            ", ".join(f"{v:.4g}" for v in st["value"])
            if isinstance(st.get("value"), list)
            else st.get("value"),
            np.sqrt(st["rss_before"] / d.n_points) if "rss_before" in st else None,
            np.sqrt(st["rss_after"] / d.n_points) if "rss_after" in st else None,
            _lr_cell(st),
            round(st["n_eff"]) if "n_eff" in st else None,
        )
        for st in d.steps
    ]
    cand_rows = [
        (
            f.effect,
            f.where,
            ", ".join(f"{k} = {v:.4g}" for k, v in f.parameters.items()) + f" {f.unit}",
            f"[{f.bounds[0]:.3g}, {f.bounds[1]:.3g}]" + (" (at bound)" if f.at_bound else ""),
            f.rms,
            f"{f.score:.1f}",
            f.n_evaluations,
            "named" if f.candidate.key in named else "",
        )
        for f in d.candidates
    ]
    what = [
        "First round of the forward selection: every candidate fitted alone on the nominal model; score = "
        "BIC on the effective sample size (lower is better). An effect is added only when the "
        "likelihood-ratio statistic on the effective sample size of the coloured residual passes the test "
        "and it explains a fifth of the residual variance above the noise floor.",
        table(("effect", "where", "fitted", "bounds", "RMS", "score", "simulations", ""), cand_rows),
    ]
    if d.candidates:
        what.append(Figure(fig_png(_candidates_figure(d)), "residual RMS after fitting each candidate"))
    sections = (
        Section("Diagnosis", tuple(summary)),
        Section(
            "Where: measured vs model, residual before and after",
            (
                Figure(
                    fig_png(d.plot()), "measured, nominal and updated replays; residuals with the noise band"
                ),
            ),
        ),
        Section("The loop split at the logged signals", tuple(split)),
        Section(
            "The gap, effect by effect (forward selection, backward pass)",
            (
                table(
                    ("effect", "step", "value", "RMS before", "RMS after", "LR statistic", "n_eff"), step_rows
                ),
            )
            if step_rows
            else ("no step: the nominal model is at the noise floor",),
        ),
        Section(
            "Windows where the residual exceeds twice the noise floor",
            (
                table(
                    ("t0 (s)", "t1 (s)", "regime", "peak |residual|"),
                    [(w.t0, w.t1, w.regime, w.peak) for w in d.windows],
                ),
            )
            if d.windows
            else ("none",),
        ),
        Section("What: every candidate effect, fitted", tuple(what)),
        Section(f"Updated spec: {updated_spec}", (("pre", updated_text),)),
    )
    meta = {
        "servosynth_version": __version__,
        "generated_at": time.strftime("%Y-%m-%d %H:%M:%S"),
        "generated_s": d.wall_time_s,
    }
    return Report("Model-discrepancy diagnosis", sections, meta)


def cmd_diagnose(args) -> int:
    from servosynth.io import load_design, load_spec_file
    from servosynth.spec import parse_spec

    spec = load_spec_file(args.spec)
    design = load_design(args.gains, spec, args.spec) if args.gains else None
    inputs = [args.spec, args.gains, args.data]
    out = Path(args.out)
    upd = (
        Path(args.updated_spec)
        if args.updated_spec
        else out.with_name(f"{Path(args.spec).stem}.updated.yaml")
    )
    for p in [out, upd] + ([args.report] if args.report else []):
        check_output_path(p, [i for i in inputs if i is not None])
    if upd.exists() and not args.overwrite:
        raise InputError(str(upd), "exists; pass --overwrite to replace it or name another --updated-spec")
    data = load_data(args.data)
    controller = controller_for(spec, design)  # a method without one is refused before anything runs
    check_data(data, spec.sample_time if controller is None else controller.T, args.data)
    d = run(spec, design, data, replay_mode=args.replay, progress=_progress if args.verbose else None)
    spec_text = Path(args.spec).read_text()
    text = updated_spec_text(spec_text, spec, d, str(args.spec))
    parse_spec(yaml.safe_load(text), str(upd))  # the updated spec must load as it is written
    write_atomic(upd, text)
    result = {
        "servosynth_version": __version__,
        "spec": str(args.spec),
        "data": str(args.data),
        **d.as_dict(str(upd)),
    }
    write_json(out, result)
    if args.report:
        from servosynth.report import write_report

        rep = diagnosis_report(
            d, spec_path=args.spec, data_path=args.data, updated_spec=upd, updated_text=text
        )
        write_report(rep, args.report)
    print(summary(result))
    return 0


def _progress(msg: str) -> None:
    print(f"diagnose: {msg}", file=sys.stderr, flush=True)


def summary(result: dict) -> str:
    open_loop = result["replay"] in ("split", "open") and not result.get("controller_replay")
    how = "plant from the logged u" if open_loop else f"{result['replay']}-loop"
    lines = [
        f"replay: {how}   noise floor {result['noise_floor']:.4g}   "
        f"RMS {result['rms_before']:.4g} -> {result['rms_after']:.4g}",
        f"  {'candidate':<22}{'where':<34}{'fitted':<34}{'RMS':>10}{'score':>10}",
    ]
    for c in result["candidates"]:
        fitted = ", ".join(f"{k} = {v:.4g}" for k, v in c["parameters"].items()) + f" {c['unit']}"
        lines.append(
            f"  {c['name']:<22}{c['where'][:33]:<34}{fitted:<34}{c['rms']:>10.4g}{c['score']:>10.1f}"
        )
    for w in result["windows"][:8]:
        lines.append(f"  residual above floor {w['t0']:.3f}-{w['t1']:.3f} s: {w['regime']}")
    lines.append(result["verdict"])
    lines.append(f"updated spec: {result['updated_spec']}")
    return "\n".join(lines)


def add_parser(sub) -> None:
    s = sub.add_parser("diagnose", help="replay a measured run, name the model's missing effect")
    s.add_argument("spec", type=Path)
    s.add_argument(
        "--gains", type=Path, help="JSON written by synth, or {'gains': {...}}; optional when u is logged"
    )
    s.add_argument("--data", type=Path, required=True, help="CSV with t, y and r and/or u")
    s.add_argument("--out", type=Path, required=True, help="diagnosis JSON")
    s.add_argument("--report", type=Path, help="self-contained HTML report")
    s.add_argument("--updated-spec", type=Path, help="default: <spec-stem>.updated.yaml next to --out")
    s.add_argument(
        "--replay",
        choices=("split", "open", "controller", "closed"),
        help="default split (plant from the logged u, controller from y and r) when u is logged, else "
        "controller (the command rebuilt from y and r through the controller, then the plant replay); "
        "closed: step statistics of the loop replayed from r",
    )
    s.add_argument("--overwrite", action="store_true", help="replace an existing updated spec")
    s.add_argument("--verbose", "-v", action="store_true", help="progress on stderr")
    s.set_defaults(func=cmd_diagnose)


if __name__ == "__main__":  # pragma: no cover
    from servosynth.cli import main

    sys.exit(main(["diagnose", *sys.argv[1:]]))
