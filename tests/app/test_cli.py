"""The command line: contract of synth --out, and one-line errors (exit 2) for bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).parents[2]
EXAMPLE = ROOT / "examples" / "kim_flexible_joint.yaml"


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "servosynth", *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


def write_spec(tmp_path, mutate=None, name="spec.yaml"):
    data = yaml.safe_load(EXAMPLE.read_text())
    data["method"]["n_starts"] = 2
    if mutate:
        mutate(data)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def assert_one_line_error(res, *words):
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_schema_and_check():
    res = run("schema")
    assert res.returncode == 0
    schema = json.loads(res.stdout)
    assert "plant" in schema["properties"] and "method" in schema["properties"]
    res = run("check", EXAMPLE)
    assert res.returncode == 0 and "ok" in res.stdout


def _set(path, value):
    def mutate(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return mutate


@pytest.mark.slow
@pytest.mark.parametrize(
    "mutate, words",
    [
        (_set(("method", "bogus"), 1), ("method.bogus", "unknown key")),
        (_set(("method", "h"), "two"), ("method.h",)),
        (_set(("sample_time",), -0.05), ("sample_time", "greater than 0")),
        (_set(("method", "Q"), [10, 0, 0, 0, -1000, 1000]), ("Q", "positive semidefinite")),
        (_set(("method", "Q"), [10, 0, 0]), ("Q", "6x6")),
        (_set(("plant", "parameters"), {"Jx": 1.0}), ("parameters", "unknown parameter")),
        (_set(("plant", "model"), "no_such_plant"), ("plant",)),
    ],
)
def test_bad_spec_fields(tmp_path, mutate, words):
    spec = write_spec(tmp_path, mutate)
    assert_one_line_error(run("check", spec), str(spec), *words)
    assert_one_line_error(run("synth", spec), *words)


def test_unstabilisable_plant(tmp_path):
    spec = tmp_path / "bad.yaml"
    spec.write_text(
        yaml.safe_dump(
            {
                "plant": {"model": "linear", "A": [[0, 0], [0, 1]], "B": [1, 0], "C": [1, 0]},
                "sample_time": 0.1,
                "method": {
                    "kind": "delayed_output_lq",
                    **{"h": 1, "n_delays": 1, "integrators": 1, "Q": [1, 0, 1]},
                },
            }
        )
    )
    assert_one_line_error(run("synth", spec), "plant", "not stabilisable")


@pytest.mark.slow
def test_yaml_syntax_error_and_missing_file(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("plant: {model: kim_flexible_joint\nsample_time: [0.05\n")
    assert_one_line_error(run("check", bad), str(bad), "YAML syntax error", "line")
    assert_one_line_error(run("synth", tmp_path / "nope.yaml"), "nope.yaml", "file not found")
    assert_one_line_error(
        run("verify", EXAMPLE, "--gains", tmp_path / "nope.json"), "nope.json", "file not found"
    )


def test_out_never_overwrites_the_spec(tmp_path):
    spec = write_spec(tmp_path)
    before = spec.read_text()
    assert_one_line_error(run("synth", spec, "--out", spec), "overwrite")
    assert spec.read_text() == before


@pytest.fixture(scope="module")
def synth_json(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("synth")
    spec = write_spec(tmp)
    out = tmp / "gains.json"
    res = run("synth", spec, "--out", out)
    # the LQ optimum overshoots 23.8 % on the linear loop against the spec's 20 %: exit 1, JSON written
    assert res.returncode == 1, res.stderr
    assert "overshoot" in res.stderr
    return res.stdout, json.loads(out.read_text()), spec, tmp


def test_synth_contract(synth_json):
    stdout, data, _, _ = synth_json
    for key in ("method", "gains", "cost", "spectral_radius", "status", "requirements"):
        assert key in data
    assert data["method"] == "delayed_output_lq"
    assert sorted(data["gains"]) == [f"K{i}" for i in range(1, 7)]
    assert data["status"] == "Solve_Succeeded"
    assert data["spectral_radius"] <= data["max_spectral_radius"]
    for r in data["requirements"].values():
        assert {"value", "limit", "pass"} <= set(r)
    assert data["outcome"] == "requirement_failed"
    assert data["requirements"]["overshoot"]["pass"] is False
    assert data["requirements"]["overshoot"]["value"] == pytest.approx(0.238, abs=5e-4)
    assert data["requirements"]["settling_time"]["pass"] is True
    # the relaxed optimum of examples/kim_flexible_joint.md, to the solver's tolerance
    assert data["cost"] == pytest.approx(199.3791, rel=1e-6)
    ours = [3.677, 1.058, 0.0367, 0.2236, 11.671, 12.225]
    assert [data["gains"][f"K{i}"] for i in range(1, 7)] == pytest.approx(ours, rel=2e-3)
    assert "u(k) = -(K1 y(k) + K2 y(k-2)" in data["control_law"]
    assert data["initial_condition"] == "relaxed"
    # the printed table carries the gains, the cost, the spectral radius and the status
    for word in ("K1", "K6", "cost J", "spectral radius", "Solve_Succeeded"):
        assert word in stdout
    # the paper's eq (11) gains are evaluated under the same cost, beside ours
    assert data["paper"]["cost"] > data["cost"]


@pytest.mark.slow
def test_verify_takes_synth_json_and_hand_written_gains(synth_json):
    _, data, spec, tmp = synth_json
    gains = tmp / "gains.json"
    out = tmp / "verify.json"
    res = run("verify", spec, "--gains", gains, "--out", out)
    assert res.returncode in (0, 1), res.stderr
    v = json.loads(out.read_text())
    assert set(v["limit_cycle"]) == {"predicted", "simulated", "agreement"}  # "" or why they differ
    assert set(v["limit_cycle"]["simulated"]) == {"present", "amplitude", "omega"}
    assert set(v["steady_state_error"]) == {"step", "ramp"}
    assert res.returncode == (0 if v["passed"] else 1)
    hand = tmp / "hand.json"
    hand.write_text(json.dumps({"gains": data["gains"]}))
    assert run("verify", spec, "--gains", hand).returncode == res.returncode
    hand.write_text(json.dumps({"gains": {"K1": 1.0}}))
    assert_one_line_error(run("verify", spec, "--gains", hand), "gains", "K2")


def test_the_registry_check_and_schema_import_no_casadi():
    """CasADi is imported where a solve happens: not with the methods, nor by ``check`` or ``schema``.

    The bundled examples without a plant set: checking one builds a PlantSet, whose module
    (synthesis/robust.py) imports CasADi with the plant-set problem it also defines.
    """
    import textwrap

    from tests.support import BUNDLED_EXAMPLES, LINEAR_EXAMPLES

    code = textwrap.dedent(
        f"""
        import contextlib, io, sys
        import servosynth.methods
        assert "casadi" not in sys.modules, "import servosynth.methods imports casadi"
        from servosynth.cli import main
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["schema"]) == 0
            for name in {BUNDLED_EXAMPLES + LINEAR_EXAMPLES!r}:
                assert main(["check", f"examples/{{name}}.yaml"]) == 0, name
        assert "casadi" not in sys.modules, "check or schema imports casadi"
        """
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
