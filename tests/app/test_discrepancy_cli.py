"""``servosynth diagnose``: the JSON contract, the updated spec (comments kept, intervals stated, never
overwritten unasked), the HTML report, and one-line errors (exit 2, nothing written, inputs untouched)
for bad records and gains files."""

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from benchrigs import joint as br
from servosynth.diagnose import load_data
from servosynth.errors import InputError
from servosynth.spec import load_spec


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "servosynth", *map(str, args)], capture_output=True, text=True
    )


def write_csv(path, header, rows, sep=","):
    path.write_text(header + "\n" + "\n".join(sep.join(str(v) for v in r) for r in rows) + "\n")
    return path


GOOD = [(0.01 * i, 0.0, 1.0) for i in range(20)]


@pytest.mark.parametrize(
    "header, rows, words",
    [
        ("t,y,r", [], "no data rows"),
        ("t,r", [(r[0], r[2]) for r in GOOD], "missing column 'y'"),
        ("t,y", [r[:2] for r in GOOD], "needs a column 'r'"),
        ("y,r", [r[1:] for r in GOOD], "missing column 't'"),
        ("t,y,r", GOOD[:5] + [(0.05, "", 1.0)] + GOOD[6:], "NaN"),
        ("t,y,r", GOOD[:5] + [(0.01, 0.0, 1.0)] + GOOD[6:], "not strictly increasing"),
        ("t,y,r", GOOD[:5] + [(0.05, 0.0)] + GOOD[6:], "fields"),
        ("t,y,r", GOOD[:5] + [(0.05, "abc", 1.0)] + GOOD[6:], "not a number"),
    ],
)
def test_bad_csv_is_one_clear_error(tmp_path, header, rows, words):
    p = write_csv(tmp_path / "run.csv", header, rows)
    with pytest.raises(InputError) as e:
        load_data(p)
    assert str(p) in str(e.value) and words in str(e.value)


def test_semicolons_are_detected_and_decimal_commas_named(tmp_path):
    p = write_csv(tmp_path / "run.csv", "t;y;r", GOOD, sep=";")
    assert load_data(p).n == 20
    rows = [(f"{t:.2f}".replace(".", ","), y, r) for t, y, r in GOOD]
    p = write_csv(tmp_path / "comma.csv", "t;y;r", rows, sep=";")
    with pytest.raises(InputError, match="decimal comma"):
        load_data(p)


def test_empty_and_missing_file(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty file"):
        load_data(tmp_path / "empty.csv")
    with pytest.raises(InputError, match="file not found"):
        load_data(tmp_path / "nope.csv")


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """The user's DC-motor servo spec, its gains, a bench record with a hidden 0.8 V amplifier dead band."""
    d = tmp_path_factory.mktemp("diag")
    shutil.copy(br.DC_SPEC, d / "servo.yaml")
    shutil.copy(br.DC_GAINS, d / "gains.json")
    _, _, rec, _ = br.make_case("dc/dead_zone")
    br.write_csv(rec, d / "run.csv")
    return d


@pytest.mark.slow
def test_cli_contract_updated_spec_and_report(case):
    d = case
    spec_before = (d / "servo.yaml").read_text()
    res = run(
        "diagnose",
        d / "servo.yaml",
        "--gains",
        d / "gains.json",
        "--data",
        d / "run.csv",
        "--out",
        d / "diagnosis.json",
        "--report",
        d / "diagnosis.html",
    )
    assert res.returncode == 0, res.stderr
    out = json.loads((d / "diagnosis.json").read_text())
    types = {"replay": str, "noise_floor": float, "rms_before": float, "rms_after": float, "windows": list}
    types |= {"missing_effects": list, "candidates": list, "updated_spec": str, "ambiguous": list}
    types |= {"command_log": dict, "controller_replay": dict, "measurement": dict, "steps": list}
    for k, typ in types.items():
        assert isinstance(out[k], typ), k
    assert out["replay"] == "split"
    assert all(set(c) >= {"name", "parameters", "rms", "score"} for c in out["candidates"])
    (m,) = out["missing_effects"]
    assert m["name"] == "dead_zone" and m["parameters"]["dead_zone"] == pytest.approx(0.8, rel=0.01)
    assert set(m) >= {"name", "parameters", "rms_after", "interval", "found_by"}
    assert m["interval"][0] <= m["parameters"]["dead_zone"] <= m["interval"][1]
    assert out["controller_replay"]["consistent"] is True
    upd = Path(out["updated_spec"])
    assert upd == d / "servo.updated.yaml"
    text = upd.read_text()
    assert load_spec(upd).verification.dead_zone == pytest.approx(m["parameters"]["dead_zone"], rel=1e-5)
    # the input's comments and layout are kept, the fitted value carries its interval
    for line in spec_before.splitlines():
        if line.strip().startswith("#"):
            assert line in text
    assert "  dead_zone: 0.8" in text or "  dead_zone: 0.7999" in text
    assert "95 % interval" in text
    assert (d / "servo.yaml").read_text() == spec_before  # input untouched
    html = (d / "diagnosis.html").read_text()
    assert html.count("data:image/png;base64,") >= 2 and "http" not in html.replace("http-equiv", "")
    assert "dead_zone" in html and "effect by effect" in html
    assert "<nav>" in html and "<footer>servosynth" in html  # rendered by the report writer
    # the updated spec is never overwritten unasked
    res = run("diagnose", d / "servo.yaml", "--data", d / "run.csv", "--out", d / "again.json")
    assert res.returncode == 2 and "--overwrite" in res.stderr and not (d / "again.json").exists()


def _bad_runs(case, tmp_path):
    d = case
    rows = np.loadtxt(d / "run.csv", delimiter=",", skiprows=1)
    out = {}
    ms = rows.copy()
    ms[:, 0] *= 1000
    out["milliseconds"] = (
        np.savetxt(tmp_path / "ms.csv", ms, delimiter=",", header="t,y,r,u", comments=""),
        tmp_path / "ms.csv",
        "milliseconds",
    )
    coarse = rows[::100]
    np.savetxt(tmp_path / "coarse.csv", coarse, delimiter=",", header="t,y,r,u", comments="")
    out["coarse"] = (None, tmp_path / "coarse.csv", "coarser than the controller's sample time")
    return out


@pytest.mark.slow
def test_bad_records_and_gains_exit_2_quickly_with_nothing_written(case, tmp_path):
    d = case
    gains = json.loads((d / "gains.json").read_text())
    (tmp_path / "k9.json").write_text(json.dumps({"gains": {**gains["gains"], "K9": 1.0}}))
    (tmp_path / "nan.json").write_text(json.dumps({"gains": {**gains["gains"], "K1": float("nan")}}))
    no_u = write_csv(tmp_path / "no_u.csv", "t,y,r", [(0.0005 * i, 0.0, 0.0) for i in range(400)])
    bad = {k: (p, w) for k, (_, p, w) in _bad_runs(case, tmp_path).items()}
    bad["extra gain"] = (d / "run.csv", "K9", tmp_path / "k9.json")
    bad["nan gain"] = (d / "run.csv", "must be finite", tmp_path / "nan.json")
    bad["no u, no gains"] = (no_u, "needs --gains", None)
    before = {p: p.read_bytes() for p in d.iterdir()}
    for name, spec in bad.items():
        data, words, *g = spec
        out = tmp_path / f"{name}.json"
        args = [
            "diagnose",
            d / "servo.yaml",
            "--data",
            data,
            "--out",
            out,
            "--updated-spec",
            tmp_path / "u.yaml",
        ]
        if g and g[0] is not None:
            args += ["--gains", g[0]]
        t0 = time.perf_counter()
        res = run(*args)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert res.returncode == 2, (name, res.stderr)
        assert len(lines) == 1 and words in lines[0], (name, lines)
        assert time.perf_counter() - t0 < 20, name  # refused before any simulation (process start included)
        assert not out.exists() and not (tmp_path / "u.yaml").exists(), name
    assert {p: p.read_bytes() for p in d.iterdir()} == before  # inputs untouched


def test_cli_overwrite_of_an_input_is_exit_2(case, tmp_path):
    d = case
    res = run(
        "diagnose",
        d / "servo.yaml",
        "--gains",
        d / "gains.json",
        "--data",
        d / "run.csv",
        "--out",
        tmp_path / "o.json",
        "--updated-spec",
        d / "servo.yaml",
    )
    assert res.returncode == 2 and "overwrite an input" in res.stderr
    assert not (tmp_path / "o.json").exists()
