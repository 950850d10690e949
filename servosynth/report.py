"""Design reports: one self-contained HTML file (or Markdown with PNGs beside it) per spec.

A report is data (:class:`Report`: sections of text, tables and PNG figures) built by
:func:`build_report` from a spec and, optionally, results computed earlier (the ``synth`` JSON, a
sweep frame). Rendering (:meth:`Report.to_html`, :meth:`Report.to_markdown`) needs no network: PNGs
are embedded as base64 ``data:`` URIs. :func:`write_report` writes whole or not at all.

Per method the report shows the spec, the plant's poles and frequency response, the design result
with its solver status, the requirement checklist, linear versus nonlinear sampled-data responses,
the method's own figures, a robustness summary (a small sweep) and, where the spec carries a
``paper:`` key, a "paper versus servosynth" table with tolerance and verdict per number.
"""

from __future__ import annotations

import base64
import html
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from servosynth.blocks import Figure, Section, Table, fig_png, paper_table, table
from servosynth.io import write_atomic

__all__ = ["Figure", "Report", "Section", "Table", "build_report", "write_report"]


# -- the report as data -------------------------------------------------------------------------


@dataclass(frozen=True)
class Report:
    title: str
    sections: tuple[Section, ...]
    meta: dict = field(default_factory=dict)

    def figures(self) -> list[Figure]:
        return [b for s in self.sections for b in s.blocks if isinstance(b, Figure)]

    def to_html(self) -> str:
        return _render_html(self)

    def to_markdown(self, image_dir: str) -> tuple[str, dict[str, bytes]]:
        """Markdown text and ``{file name: PNG bytes}`` of the images it links under ``image_dir``."""
        return _render_md(self, image_dir)


def _sweep_section(frame, varied, note: str) -> Section:
    from servosynth.sweep import plot_sweep

    n = len(frame)
    st = int(frame["stable"].sum())
    amp = frame["limit_cycle_amplitude"].to_numpy(float)
    blocks = [
        note,
        table(
            (
                "points",
                "stable",
                "unstable",
                "max limit-cycle amplitude",
                "max |steady-state error|",
                "max overshoot",
                "max peak effort",
            ),
            [
                (
                    n,
                    st,
                    n - st,
                    np.nanmax(amp) if np.isfinite(amp).any() else None,
                    frame["steady_state_error"].max(),
                    frame["overshoot"].max(),
                    frame["peak_effort"].max(),
                )
            ],
        ),
        Figure(
            fig_png(plot_sweep(frame, varied)), "Stability region and limit-cycle amplitude over the sweep"
        ),
    ]
    cols = [*varied, "stable", "limit_cycle_amplitude", "steady_state_error", "overshoot", "peak_effort"]
    if n <= 40:
        blocks.append(table(cols, frame[cols].itertuples(index=False, name=None), "every sweep point"))
    return Section("Robustness summary", tuple(blocks))


def _default_sweep(spec_data, gains_json, grid, note, workers):
    from servosynth.sweep import grid_points, run_sweep

    pts = grid_points([(k, np.asarray(v, float)) for k, v in grid])
    res = run_sweep(spec_data, gains_json, pts, workers=workers, progress=False)
    return _sweep_section(
        res.frame,
        res.varied,
        f"{note} {len(pts)} points on {res.workers} {res.executor}, {res.wall_time_s:.1f} s. "
        "Run a larger one with `servosynth sweep` and pass it with `--sweep FILE.parquet`.",
    )


# -- building and writing -------------------------------------------------------------------------


def default_grid(spec) -> list[tuple[str, tuple[float, ...]]]:
    """The report's robustness grid: the plant's report factors that this spec has, on their default grids."""
    from servosynth import methods

    factors = {**spec.plant.sweep_factors(), **methods.get(spec.method.kind).sweep_factors(spec)}
    return [(name, factors[name].grid) for name in type(spec.plant).report_factors if name in factors]


def build_report(
    spec,
    spec_data: dict,
    *,
    spec_text: str | None = None,
    source: str = "spec",
    design=None,
    sweep_frame=None,
    quick: bool = False,
    workers: int | None = None,
) -> Report:
    """Compute everything a report shows and return it as data.

    Parameters
    ----------
    spec
        The validated spec (:func:`servosynth.spec.load_spec`).
    spec_data : dict
        The same spec as a mapping (for the sweep workers).
    design : Design or Gains, optional
        What ``synth`` computed (:func:`servosynth.io.load_design` reads its JSON back). Omitted, or
        gains without the design data (a :class:`~servosynth.design.Gains`), ``synth`` runs first (and
        the given gains replace the synthesised ones).
    sweep_frame : pandas.DataFrame, optional
        A sweep (``servosynth sweep`` Parquet) for the robustness summary; otherwise the default grid of
        the plant's report factors runs (not with ``quick`` for methods whose points are slow).
    quick : bool
        Skip the slow nonlinear robot simulations and their default sweep (the report says so).
    """
    from servosynth import __version__, methods
    from servosynth.design import Design

    t0 = time.perf_counter()
    method = methods.get(spec.method.kind)
    kind = spec.method.kind
    if isinstance(design, Design):
        origin = "the given synth JSON"
    else:
        given, design, origin = design, method.synth(spec), "synth run for this report"
        if given is not None:  # hand-written gains override the synthesised ones
            design = design.with_gains(given.gains)
            origin = "synth run for the design data; gains from the given file"
    ctx: dict[str, Any] = {"quick": quick}
    secs = [
        Section(
            "Spec",
            (
                f"Source: {source}. Method {kind} ({method.title}), plant {spec.plant.model}; "
                f"design from {origin}.",
                ("pre", spec_text or _yaml(spec_data)),
            ),
        )
    ]
    secs += method.report_sections(spec, design, ctx)
    grid = default_grid(spec)
    if sweep_frame is not None:
        from servosynth.methods import METRICS

        varied = [c for c in sweep_frame.columns if c not in (*METRICS, "error")]
        secs.append(_sweep_section(sweep_frame, varied, "Sweep given with --sweep."))
    elif grid and not (quick and method.slow_sweep):
        secs.append(
            _default_sweep(spec_data, {"gains": design.gains}, grid, "Default robustness grid:", workers)
        )
    else:
        why = "quick report" if grid else "the plant declares no report factors"
        secs.append(
            Section(
                "Robustness summary",
                (
                    f"No sweep in this report ({why}). Run `servosynth sweep {source} --vary ... "
                    "--out sweep.parquet` and pass `--sweep sweep.parquet`.",
                ),
            )
        )
    if spec.paper is not None:
        rows = method.paper_rows(spec, design, ctx)
        if rows:
            secs.append(Section("Paper versus servosynth", (paper_table(rows),)))
    title = spec.name or Path(source).stem
    meta = {
        "servosynth_version": __version__,
        "generated_s": time.perf_counter() - t0,
        "generated_at": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    return Report(f"servosynth report: {title}", tuple(secs), meta)


def _yaml(data) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.8em 0;font-size:.9em}
th,td{border:1px solid #bbb;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f0f0f0}caption{caption-side:bottom;font-size:.85em;color:#555;text-align:left}
td.pass{background:#e3f6e3}td.FAIL{background:#fbe0e0}td.info{background:#eef}
pre{background:#f7f7f7;padding:.8em;overflow-x:auto;font-size:.85em}
figure{margin:1em 0}figcaption{font-size:.85em;color:#555}img{max-width:100%}
nav ul{columns:2}footer{margin-top:3em;font-size:.8em;color:#777}
"""


def _slug(i: int, title: str) -> str:
    return f"s{i}-" + "".join(ch if ch.isalnum() else "-" for ch in title.lower()).strip("-")


def _render_html(rep: Report) -> str:
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(rep.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(rep.title)}</h1>",
        "<nav><ul>",
    ]
    for i, s in enumerate(rep.sections):
        parts.append(f'<li><a href="#{_slug(i, s.title)}">{e(s.title)}</a></li>')
    parts.append("</ul></nav>")
    for i, s in enumerate(rep.sections):
        parts.append(f'<section id="{_slug(i, s.title)}"><h2>{e(s.title)}</h2>')
        for b in s.blocks:
            if isinstance(b, str):
                parts.append(f"<p>{e(b)}</p>")
            elif isinstance(b, tuple) and b[0] == "pre":
                parts.append(f"<pre>{e(b[1])}</pre>")
            elif isinstance(b, Table):
                parts.append("<table>")
                if b.caption:
                    parts.append(f"<caption>{e(b.caption)}</caption>")
                parts.append(
                    "<thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in b.header) + "</tr></thead><tbody>"
                )
                for r in b.rows:
                    cells = []
                    for c in r:
                        cls = f' class="{c}"' if c in ("pass", "FAIL", "info") else ""
                        cells.append(f"<td{cls}>{e(c)}</td>")
                    parts.append("<tr>" + "".join(cells) + "</tr>")
                parts.append("</tbody></table>")
            elif isinstance(b, Figure):
                data = base64.b64encode(b.png).decode("ascii")
                parts.append(
                    f'<figure><img src="data:image/png;base64,{data}" alt="{e(b.caption)}">'
                    f"<figcaption>{e(b.caption)}</figcaption></figure>"
                )
        parts.append("</section>")
    m = rep.meta
    parts.append(
        f"<footer>servosynth {e(str(m.get('servosynth_version', '')))}, generated "
        f"{e(str(m.get('generated_at', '')))} in {m.get('generated_s', 0):.1f} s.</footer></body></html>"
    )
    return "\n".join(parts) + "\n"


def _md_cell(c: str) -> str:
    return c.replace("|", "\\|").replace("\n", " ")


def _render_md(rep: Report, image_dir: str) -> tuple[str, dict[str, bytes]]:
    lines, images = [f"# {rep.title}", ""], {}
    for s in rep.sections:
        lines += [f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, str):
                lines += [b, ""]
            elif isinstance(b, tuple) and b[0] == "pre":
                lines += ["```", b[1].rstrip("\n"), "```", ""]
            elif isinstance(b, Table):
                lines.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
                lines.append("|" + "---|" * len(b.header))
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b.rows]
                lines += (["", f"*{b.caption}*"] if b.caption else []) + [""]
            elif isinstance(b, Figure):
                name = f"fig-{len(images) + 1:02d}.png"
                images[name] = b.png
                lines += [f"![{b.caption}]({image_dir}/{name})", ""]
    return "\n".join(lines) + "\n", images


def write_report(rep: Report, out: str | Path, fmt: str = "html") -> list[Path]:
    """Write the report whole or not at all; returns the paths written.

    ``html``: one file. ``md``: ``out`` plus a directory ``<stem>_files/`` with the PNGs (replaced as a
    whole: built in a temporary directory, then renamed).
    """
    out = Path(out)
    if fmt == "html":
        write_atomic(out, rep.to_html())
        os.chmod(out, 0o644)  # mkstemp makes 0600; a report is for colleagues
        return [out]
    if fmt != "md":
        raise ValueError(f"unknown report format {fmt!r}")
    dname = f"{out.stem}_files"
    text, images = rep.to_markdown(dname)
    parent = out.resolve().parent
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{dname}."))
    try:
        for name, data in images.items():
            (tmp / name).write_bytes(data)
        final = parent / dname
        old = None
        if final.exists():
            old = parent / f".{dname}.old.{os.getpid()}"
            final.rename(old)
        tmp.rename(final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        os.chmod(final, 0o755)
        write_atomic(out, text)
        os.chmod(out, 0o644)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out, parent / dname]


# -- command line ---------------------------------------------------------------------------------


def add_parser(sub) -> None:
    """Register ``servosynth report`` on the CLI's subparsers."""
    s = sub.add_parser("report", help="write a self-contained design report (HTML or Markdown)")
    s.add_argument("spec", type=Path)
    s.add_argument("--gains", type=Path, help="JSON written by synth (otherwise synth runs first)")
    s.add_argument("--out", type=Path, required=True, help="report file (.html, or .md with --format md)")
    s.add_argument("--format", choices=("html", "md"), default=None, help="default: from the --out suffix")
    s.add_argument(
        "--sweep", type=Path, help="Parquet written by servosynth sweep, for the robustness summary"
    )
    s.add_argument(
        "--quick", action="store_true", help="skip the slow robot simulations and the default sweep"
    )
    s.add_argument("--workers", type=int, default=None, help="processes for the default sweep")
    s.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    import yaml

    from servosynth.errors import InputError
    from servosynth.io import check_output_path, load_design, load_spec_file

    spec = load_spec_file(args.spec)
    inputs = [args.spec, args.gains, args.sweep]
    check_output_path(args.out, inputs)
    fmt = args.format or ("md" if args.out.suffix.lower() in (".md", ".markdown") else "html")
    design = load_design(args.gains, spec, args.spec) if args.gains else None
    frame = None
    if args.sweep:
        import pandas as pd

        if not args.sweep.is_file():
            raise InputError(str(args.sweep), "file not found")
        try:
            frame = pd.read_parquet(args.sweep)
        except Exception as exc:  # pyarrow raises several types for a file that is not Parquet
            raise InputError(str(args.sweep), f"cannot read Parquet: {exc}") from None
        if "stable" not in frame.columns:
            raise InputError(str(args.sweep), "not a servosynth sweep (no 'stable' column)")
    text = args.spec.read_text()
    rep = build_report(
        spec,
        yaml.safe_load(text),
        spec_text=text,
        source=str(args.spec),
        design=design,
        sweep_frame=frame,
        quick=args.quick,
        workers=args.workers,
    )
    paths = write_report(rep, args.out, fmt)
    print(
        f"report: {', '.join(map(str, paths))} ({len(rep.figures())} figure"
        f"{'' if len(rep.figures()) == 1 else 's'}, "
        f"{rep.meta['generated_s']:.1f} s)"
    )
    return 0


# -- spec reference generated from the schema -----------------------------------------------------


def schema_markdown() -> str:
    """The spec reference as Markdown tables, generated from the pydantic JSON Schema."""
    from servosynth.spec import schema

    sch = schema()
    defs = sch.get("$defs", {})

    def typ(p) -> str:
        if not isinstance(p, dict):
            return "any"
        if "prefixItems" in p:
            return "(" + ", ".join(typ(q) for q in p["prefixItems"]) + ")"
        if "$ref" in p:
            return p["$ref"].split("/")[-1]
        if "const" in p:
            return f"`{p['const']!r}`"
        if "enum" in p:
            return " \\| ".join(f"`{v!r}`" for v in p["enum"])
        if "anyOf" in p or "oneOf" in p:
            return " or ".join(typ(q) for q in p.get("anyOf", p.get("oneOf")))
        t = p.get("type", "any")
        if t == "array":
            return f"list of {typ(p.get('items', {}))}"
        if t == "object" and "additionalProperties" in p:
            return f"map of {typ(p['additionalProperties'])}"
        return t

    def limits(p) -> str:
        out = []
        for k, s in (
            ("exclusiveMinimum", ">"),
            ("minimum", "≥"),
            ("exclusiveMaximum", "<"),
            ("maximum", "≤"),
        ):
            if k in p:
                out.append(f"{s} {p[k]}")
        for q in p.get("anyOf", []):
            out += [lim for lim in [limits(q)] if lim]
        return ", ".join(out)

    def block(name, d) -> list[str]:
        req = set(d.get("required", []))
        lines = [f"### `{name}`", ""]
        if d.get("description"):
            lines += [" ".join(d["description"].split()), ""]
        lines += ["| field | type | default | constraint | description |", "|---|---|---|---|---|"]
        for f, p in d.get("properties", {}).items():
            default = "required" if f in req else f"`{p.get('default')!r}`" if "default" in p else ""
            desc = " ".join(p.get("description", "").split()).replace("|", "\\|")
            lines.append(f"| `{f}` | {typ(p)} | {default} | {limits(p)} | {desc} |")
        return lines + [""]

    lines = ["<!-- generated by `python -m servosynth.report schema`; do not edit by hand -->", ""]
    lines += block("spec (top level)", sch)
    for name in sorted(defs):
        lines += block(name, defs[name])
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["schema"]:
        print(schema_markdown())
    else:
        print("usage: python -m servosynth.report schema   (spec reference as Markdown)", file=sys.stderr)
        sys.exit(2)
