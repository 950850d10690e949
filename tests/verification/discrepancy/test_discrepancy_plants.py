"""``diagnose`` on plants the project does not bundle: the toy speed loop registered at run time
(tests/app/test_extending.py), driven open loop by a command staircase on the independent bench rig.

The rig writes the toy's equation ``tau w' = -w + gain u - friction sign(w)`` again from its
physical parameters; the diagnosis sees only the toy spec (registered in this process) and the record.
"""

import json

import pytest
import yaml

from benchrigs import joint as br
from servosynth import cli
from servosynth.spec import load_spec
from tests.app.test_extending import ToyPlantSpec, toys  # noqa: F401  (the fixture registers the toy)


def _toy_record(tau: float, dead_band: float, tf: float = 4.0):
    gain, friction = ToyPlantSpec.model_fields["gain"].default, ToyPlantSpec.model_fields["friction"].default
    section = {
        "A": [[-1.0 / tau]],
        "B": [gain / tau],
        "C": [1.0],
        "E_disturbance": [1.0 / tau],
        "friction": [{"level": friction, "velocity_index": 0, "column": [1.0 / tau]}],
    }
    levels = [(0.3, 1.0), (0.9, -0.6), (1.5, 2.0), (2.1, 0.4), (2.7, -1.5), (3.3, 0.15)]
    bench = br.Bench(sensor_noise=2e-3, adc_step=1e-3, dead_band=(dead_band, dead_band), seed=21)
    return br.run(
        br.linear_plant(section),
        br.OpenLoop(0.01),
        bench,
        br.steps(*levels, t_final=tf),
        tf,
        record_dt=0.0025,
        rec_noise=1e-3,
        rec_quantum=2**-12,
        u_quantum=20 / 65536,
    )


@pytest.mark.slow
def test_diagnose_a_plant_registered_at_run_time(toys, tmp_path, capsys):  # noqa: F811
    spec = tmp_path / "toy.yaml"
    data = {"plant": {"model": "toy_speed_loop"}, "method": {"kind": "toy_pi"}, "sample_time": 0.01}
    spec.write_text("# the toy speed loop\n" + yaml.safe_dump(data))
    rec = _toy_record(tau=0.26, dead_band=0.2)  # the spec says tau = 0.2 s and no dead band
    br.write_csv(rec, tmp_path / "run.csv", columns=("t", "y", "u"))
    out = tmp_path / "d.json"
    assert cli.main(["diagnose", str(spec), "--data", str(tmp_path / "run.csv"), "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    named = {m["name"]: m for m in d["missing_effects"]}
    assert set(named) == {"time_scale", "dead_zone"}, d["verdict"]
    assert named["time_scale"]["parameters"]["scale"] == pytest.approx(1.3, rel=0.02)
    assert named["dead_zone"]["parameters"]["dead_zone"] == pytest.approx(0.2, rel=0.03)
    assert d["rms_after"] <= 1.15 * d["measurement"]["replay_floor"]
    upd = load_spec(d["updated_spec"])  # the toy's own spec section, rewritten through its parameters
    assert upd.plant.tau == pytest.approx(0.26, rel=0.02) and upd.verification.dead_zone == pytest.approx(
        0.2, rel=0.03
    )
    assert "# the toy speed loop" in (tmp_path / "toy.updated.yaml").read_text()
