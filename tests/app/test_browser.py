"""Each bundled example's report (the papers' and a linear plant's) rendered in headless Debian chromium:
no missing image, no broken table, no console message. A screenshot of each is kept under
test-artifacts/ (path printed).

The reports are built with the examples' effort knobs lowered (one IPOPT start, a 2-point θ2 grid, no μ*
bisection, no NLP cross-check or coupled K_I sweep) and ``quick=True`` (no robot simulations): the same
report code and sections, at a cost a CI run can afford.
"""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]
LIGHTER = {
    "kim_flexible_joint": {"n_starts": 1},
    "kang_scara": {"theta2_grid": 2, "mu_star_simulation": None},
    "nikolic_rzryry": {"nlp_cross_check": False, "coupled_K_I": False},
    "two_mass_drive": {"n_starts": 1},  # a user's linear plant with two named friction elements
}

if CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError(
            "CI is set but chromium is missing: .ci/run installs it (apt-get install chromium)"
        )
    pytestmark = pytest.mark.skip(reason="chromium not installed (apt-get install chromium); CI installs it")

# Appended to a copy of the report: checks what the browser actually rendered and logs only on failure.
CHECK = """<script>
window.addEventListener("load", function () {
  var bad = [];
  Array.prototype.forEach.call(document.images, function (im, i) {
    if (!im.complete || im.naturalWidth === 0) bad.push("image " + i + " not rendered");
  });
  document.querySelectorAll("table").forEach(function (t, i) {
    var head = t.tHead && t.tHead.rows.length ? t.tHead.rows[0].cells.length : 0;
    if (head < 1) bad.push("table " + i + " has no header row");
    if (!t.tBodies.length || !t.tBodies[0].rows.length) bad.push("table " + i + " has no rows");
    Array.prototype.forEach.call(t.tBodies.length ? t.tBodies[0].rows : [], function (r, j) {
      if (r.cells.length !== head)
        bad.push("table " + i + " row " + j + ": " + r.cells.length + " cells, " + head + " headers");
    });
  });
  var out = document.createElement("pre");
  out.id = "servosynth-check";
  out.textContent = JSON.stringify({images: document.images.length,
                                    tables: document.querySelectorAll("table").length, problems: bad});
  document.body.appendChild(out);
  if (bad.length) console.error("report check failed: " + bad.join("; "));
});
</script>"""


def _chromium(args, profile, timeout=120):
    return subprocess.run(
        [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.slow
@pytest.mark.parametrize("example", list(LIGHTER))
def test_report_renders_in_chromium(example, tmp_path):
    from servosynth.report import build_report, write_report
    from servosynth.spec import parse_spec

    path = ROOT / "examples" / f"{example}.yaml"
    data = yaml.safe_load(path.read_text())
    data["method"].update(LIGHTER[example])
    rep = build_report(parse_spec(data), data, source=str(path), quick=True, workers=2)
    report = tmp_path / f"{example}.html"
    write_report(rep, report)
    probe = tmp_path / "probe.html"
    probe.write_text(report.read_text().replace("</body>", CHECK + "</body>"))

    run = _chromium(
        ["--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()],
        tmp_path / "profile",
    )
    assert run.returncode == 0, run.stderr[-2000:]
    marker = '<pre id="servosynth-check">'
    assert marker in run.stdout, "the check script did not run"
    result = json.loads(run.stdout.split(marker, 1)[1].split("</pre>", 1)[0].replace("&quot;", '"'))
    console = [ln for ln in run.stderr.splitlines() if ":CONSOLE" in ln]
    assert result["problems"] == [], result["problems"]
    assert console == [], console
    assert result["images"] == len(rep.figures()) >= 1
    assert result["tables"] >= 4

    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / f"report-{example}.png"
    run = _chromium(
        ["--window-size=1280,4000", f"--screenshot={shot}", report.as_uri()], tmp_path / "profile"
    )
    assert run.returncode == 0 and shot.stat().st_size > 10_000
    print(f"screenshot: {shot}")
