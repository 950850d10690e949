"""Reports: self-contained HTML, Markdown with PNGs, atomic writes, and the paper-versus-servosynth table."""

import re
from pathlib import Path

import pytest
import yaml

from servosynth.report import build_report, write_report
from servosynth.spec import parse_spec

KIM = Path(__file__).resolve().parents[2] / "examples" / "kim_flexible_joint.yaml"


@pytest.fixture(scope="module")
def kim_report():
    data = yaml.safe_load(KIM.read_text())
    data["method"]["n_starts"] = 1  # one IPOPT start keeps the synth inside the report short
    spec = parse_spec(data)
    return spec, build_report(spec, data, source=str(KIM), quick=True)


@pytest.mark.slow
def test_html_is_self_contained(kim_report, tmp_path):
    spec, rep = kim_report
    out = tmp_path / "r.html"
    write_report(rep, out)
    text = out.read_text()
    assert not re.search(r"""(src|href)=["'](https?:)?//""", text)  # nothing fetched from a network
    imgs = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(imgs) == len(rep.figures()) >= 4
    titles = [s.title for s in rep.sections]
    for t in (
        "Spec",
        "Plant",
        "Design result",
        "Requirement checklist",
        "Describing function and limit cycles",
        "Linear versus nonlinear sampled-data responses",
        "Robustness summary",
        "Paper versus servosynth",
    ):
        assert t in titles
    assert "Solve_Succeeded" in text


def test_paper_table_reproduces_table1(kim_report):
    spec, rep = kim_report
    table = next(s for s in rep.sections if s.title == "Paper versus servosynth").blocks[0]
    rows = {r[0]: r for r in table.rows}
    t1 = spec.paper.table1
    for name in t1:
        for key in ("omega", "M_volts", "M1"):
            q, paper, ours, tol, verdict, _ = rows[f"{name} DF {key}"]
            assert float(paper) == pytest.approx(getattr(t1[name].describing_function, key))
            assert verdict == (
                "pass" if abs(float(ours) - float(paper)) <= 0.05 * abs(float(paper)) else "FAIL"
            )
            assert verdict == "pass"  # Table 1 within 5 %


def test_markdown_writes_pngs_beside_it(kim_report, tmp_path):
    _, rep = kim_report
    out = tmp_path / "r.md"
    paths = write_report(rep, out, "md")
    text = out.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(rep.figures()) and paths[1].is_dir()
    for link in links:
        assert (tmp_path / link).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_written_whole_or_not_at_all(kim_report, tmp_path, monkeypatch):
    import servosynth.report as R

    _, rep = kim_report
    out = tmp_path / "r.html"
    out.write_text("previous report")

    def boom(self):
        raise RuntimeError("render failed")

    monkeypatch.setattr(R.Report, "to_html", boom)
    with pytest.raises(RuntimeError):
        write_report(rep, out)
    assert out.read_text() == "previous report"
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]


def test_cli_report_errors(tmp_path):
    from servosynth.cli import main

    assert main(["report", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "r.html")]) == 2
    assert main(["report", str(KIM), "--out", str(KIM)]) == 2  # never overwrites the spec


def test_schema_markdown_covers_every_field():
    from servosynth.report import schema_markdown
    from servosynth.spec import schema

    md = schema_markdown()
    sch = schema()
    for name, d in [("spec (top level)", sch), *sch["$defs"].items()]:
        assert f"### `{name}`" in md
        for f in d.get("properties", {}):
            assert f"| `{f}` |" in md
