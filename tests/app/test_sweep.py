"""Sweeps: point definitions, named factors, per-point metrics, Parquet output, local vs Dask equality."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from servosynth.errors import InputError
from servosynth.sweep import (
    METRICS,
    apply_point,
    evaluate_point,
    grid_points,
    parse_vary,
    run_sweep,
    sample_points,
)

KIM = Path(__file__).resolve().parents[2] / "examples" / "kim_flexible_joint.yaml"


@pytest.fixture(scope="module")
def kim():
    data = yaml.safe_load(KIM.read_text())
    return data, {"gains": data["paper"]["gains"]}  # eq (11): a stable design that needs no synth


def test_grid_is_full_factorial_last_fastest():
    pts = grid_points([parse_vary("a=0:1:2"), parse_vary("b=1:3:3")])
    assert [tuple(p.values()) for p in pts] == [(0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3)]
    with pytest.raises(InputError):
        parse_vary("a=0:1")
    with pytest.raises(InputError):
        grid_points([parse_vary("a=0:1:2"), parse_vary("a=0:1:2")])


def test_samples_reproducible_and_in_box():
    a = sample_points([("x", 1.0, 2.0), ("y", -1.0, 0.0)], 50, seed=3)
    assert a == sample_points([("x", 1.0, 2.0), ("y", -1.0, 0.0)], 50, seed=3)
    x = np.array([[p["x"], p["y"]] for p in a])
    assert np.all((x[:, 0] >= 1) & (x[:, 0] <= 2) & (x[:, 1] >= -1) & (x[:, 1] <= 0))
    # they fill the box (not one point repeated) and another seed draws other points
    assert len({tuple(r) for r in x}) == 50 and np.ptp(x, axis=0) == pytest.approx([1.0, 1.0], abs=0.1)
    assert sample_points([("x", 1.0, 2.0), ("y", -1.0, 0.0)], 50, seed=4) != a


def test_named_factors_and_dotted_paths(kim):
    from servosynth.plants.kim import KimParameters

    data, _ = kim
    d, opts = apply_point(data, {"load_inertia_scale": 2.0, "friction_scale": 0.5, "sensor_lag": 0.01})
    p0 = KimParameters()
    assert d["plant"]["parameters"]["J"] == pytest.approx(2 * p0.J)
    assert d["plant"]["parameters"]["Fm"] == pytest.approx(0.5 * p0.Fm)
    assert d["verification"]["sensor_lag"] == 0.01 and opts == {}
    assert data["plant"]["parameters"] == {}  # the input mapping is not modified
    d, _ = apply_point(data, {"plant.parameters.Ks": 150.0})
    assert d["plant"]["parameters"]["Ks"] == 150.0
    with pytest.raises(InputError, match="factors: friction_scale, load_inertia_scale, sensor_lag"):
        apply_point(data, {"mu_scale": 2.0})
    with pytest.raises(InputError, match="load_inertia_scale must lie in"):
        apply_point(data, {"load_inertia_scale": -1.0})


def test_point_metrics_follow_the_model(kim):
    from servosynth.plants import kim_flexible_joint
    from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
    from servosynth.verification.checks import detect_limit_cycle
    from servosynth.verification.references import Step
    from servosynth.verification.sampled import simulate

    data, g = kim
    base = evaluate_point(data, g, {"friction_scale": 1.0})
    none = evaluate_point(data, g, {"friction_scale": 0.0})
    assert base["error"] == "" and base["stable"] and none["stable"]
    assert set(METRICS) <= set(base)
    # eq (11) gains hunt in a friction limit cycle (Table 1, L1): the point equals verify's run
    # (0.2 V step, 60 s, last 30 %) done directly, and the amplitude test_simulate pins (1e-6)
    ctrl = DelayedOutputController.from_dict(DelayedOutputStructure(0.05), g["gains"])
    sol = simulate(kim_flexible_joint(), ctrl, Step(0.2), 60.0)
    assert base["limit_cycle_amplitude"] == detect_limit_cycle(sol.t, sol.y).amplitude
    assert base["limit_cycle_amplitude"] == pytest.approx(0.01911467, rel=1e-6)
    assert base["overshoot"] == pytest.approx(0.3357082, rel=1e-6)  # friction makes it overshoot more
    # without friction no cycle, the integrators remove the step error, and the overshoot is the
    # linear loop's at the samples (28.1 % in examples/kim_flexible_joint.md)
    assert none["limit_cycle_amplitude"] == 0.0
    assert none["steady_state_error"] < 1e-15
    assert none["overshoot"] == pytest.approx(0.2814110, rel=1e-6)
    huge = evaluate_point(data, g, {"plant.parameters.Ka": 60.0})  # ten times the amplifier gain
    assert not huge["stable"] and huge["error"] == ""


def test_cli_writes_parquet_one_row_per_point(kim, tmp_path):
    import json

    from servosynth.cli import main

    data, g = kim
    gf = tmp_path / "g.json"
    gf.write_text(json.dumps(g))
    out = tmp_path / "s.parquet"
    rc = main(
        [
            "sweep",
            str(KIM),
            "--gains",
            str(gf),
            "--out",
            str(out),
            "--workers",
            "2",
            "--vary",
            "friction_scale=0.5:1.5:2",
            "--vary",
            "load_inertia_scale=0.8:1.2:2",
        ]
    )
    assert rc == 0
    f = pd.read_parquet(out)
    assert len(f) == 4
    assert list(f.columns[:2]) == ["friction_scale", "load_inertia_scale"]
    assert set(METRICS) <= set(f.columns) and f["stable"].dtype == bool
    assert f["friction_scale"].tolist() == [0.5, 0.5, 1.5, 1.5]
    assert f["load_inertia_scale"].tolist() == [0.8, 1.2, 0.8, 1.2]
    # every row is the point evaluated on its own (the worker processes change nothing)
    for row in f.to_dict("records"):
        point = {k: row[k] for k in ("friction_scale", "load_inertia_scale")}
        assert {k: row[k] for k in METRICS} == {
            k: v for k, v in evaluate_point(data, g, point).items() if k in METRICS
        }
    assert f["stable"].all() and (f["error"] == "").all()
    # more friction, more inertia: a larger hunt (half and 1.5 times the levels bracket L1's 0.0191 V)
    amp = f["limit_cycle_amplitude"].to_numpy()
    assert amp[0] == pytest.approx(0.009723381, rel=1e-6) and amp[3] == pytest.approx(0.02952339, rel=1e-6)
    assert main(["sweep", str(KIM), "--gains", str(gf), "--out", str(out), "--vary", "nope=1:2:2"]) == 2


@pytest.mark.slow
def test_dask_local_cluster_equals_local_run(kim):
    from distributed import LocalCluster

    data, g = kim
    pts = grid_points([parse_vary("friction_scale=0.5:2:2"), parse_vary("load_inertia_scale=0.7:1.3:2")])
    local = run_sweep(data, g, pts, workers=2, progress=False).frame
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_sweep(data, g, pts, scheduler=cluster.scheduler_address, progress=False)
    assert remote.executor.startswith("dask") and remote.workers == 2
    pd.testing.assert_frame_equal(local, remote.frame, check_exact=True)
