"""The exit-code contract of README.md's table, per method: 1 with the JSON written and the failure named;
and the same spec giving byte-identical gains JSON from run to run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import yaml

from tests.support import example_data

TIMINGS = ("timings_s", "wall_time_s")


def run(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "servosynth", *map(str, args)],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
    )


def write(tmp_path, data, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def _fast_nikolic():
    d = example_data("nikolic_rzryry")
    d["method"].update(
        nlp_cross_check=False,
        coupled_K_I=False,
        gripper=False,
        schedule_steps=[1.0],
        coupled_schedule_steps=None,
    )
    d.pop("paper")
    return d


def _failing(name):
    """A spec of each method whose design runs but fails: a requirement, or the method's assumption."""
    if name == "dc_motor_servo":
        d = example_data(name)
        # the plain LQ optimum (requirements not imposed) under the bound the spec states settles in
        # about 0.5 s
        d["requirements"]["settling_time"] = 0.3
        d["method"].update(max_spectral_radius=0.99, requirements_as_constraints=False)
        return d, "settling_time"
    if name == "nikolic_rzryry":
        d = _fast_nikolic()
        d["requirements"] = {"overshoot": 0.0}
        return d, "overshoot"
    d = example_data("kang_scara")  # no requirements: exit 1 when Assumption 4 fails (γ1 outside Γ*)
    d["method"].update(gamma1=1.0, mu_star_simulation=None, theta2_grid=2, computational_delay=0.0)
    d["plant"]["payload_range"] = [0.0, 0.0]
    d.pop("sample_time")
    d.pop("paper")
    return d, "Γ*"


@pytest.mark.parametrize(
    "name",
    ["dc_motor_servo", "nikolic_rzryry", pytest.param("kang_scara", marks=pytest.mark.slow)],
)
def test_synth_exits_1_with_the_json_written_and_the_failure_named(name, tmp_path):
    data, what = _failing(name)
    spec, out = write(tmp_path, data), tmp_path / "gains.json"
    res = run("synth", spec, "--out", out)
    assert res.returncode == 1, res.stderr
    last = [ln for ln in res.stderr.splitlines() if ln.startswith("servosynth:")]
    assert len(last) == 1 and what in last[0], res.stderr
    result = json.loads(out.read_text())
    assert result["outcome"] in ("requirement_failed", "infeasible")
    assert result["gains"]
    if result["outcome"] == "requirement_failed":
        assert any(not r["pass"] for r in result["requirements"].values())


def _without_timings(obj):
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if k not in TIMINGS}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


@pytest.mark.slow
def test_synth_is_deterministic_run_to_run(tmp_path):
    """Two fresh interpreters (different hash seeds): the same bytes once the timings are left out."""
    data = example_data("dc_motor_servo")
    data["method"]["n_starts"] = 3
    spec = write(tmp_path, data)
    texts = []
    for seed in ("1", "2"):
        out = tmp_path / f"gains{seed}.json"
        res = run("synth", spec, "--out", out, env={"PYTHONHASHSEED": seed})
        assert res.returncode in (0, 1), res.stderr
        texts.append(json.dumps(_without_timings(json.loads(out.read_text())), indent=2))
    assert texts[0] == texts[1]
    assert json.loads(texts[0])["gains"]
