"""``servosynth sweep`` from the command line: random samples (--samples/--seed), a Dask scheduler
(--scheduler), the Parquet values against :func:`servosynth.sweep.evaluate_point`, and the robot
factors (``payload`` of Kang and Nikolić, Kang's ``mu_scale``) with pinned values.

Kim's points use the exact simulator (pinned at 1e-6, as test_sweep); Kang's and Nikolić's use CVODES /
Radau at rtol 1e-6, which agree with rtol 1e-10 runs of the same points to 1e-7 relative (measured when
these pins were set), so 1e-5.
"""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from servosynth.sweep import METRICS, evaluate_point, sample_points
from tests.support import EXAMPLES, example_data, light_example, run_cli

KIM = EXAMPLES / "kim_flexible_joint.yaml"
BOX = [("friction_scale", 0.5, 1.5), ("load_inertia_scale", 0.8, 1.2)]


@pytest.fixture(scope="module")
def eq11(tmp_path_factory):
    """The eq (11) gains as a gains file, and as the JSON object sweeps take."""
    g = {"gains": example_data("kim_flexible_joint")["paper"]["gains"]}
    path = tmp_path_factory.mktemp("eq11") / "eq11.json"
    path.write_text(json.dumps(g))
    return path, g


def _vary_box():
    return [a for name, lo, hi in BOX for a in ("--vary", f"{name}={lo}:{hi}")]


@pytest.mark.slow
def test_samples_are_reproducible_for_one_seed_and_differ_for_another(eq11, tmp_path, capsys):
    from servosynth.cli import main

    gains, g = eq11
    out1, out1b, out2 = (tmp_path / f"{n}.parquet" for n in ("s1", "s1b", "s2"))
    res = run_cli(
        "sweep",
        KIM,
        "--gains",
        gains,
        *_vary_box(),
        "--samples",
        3,
        "--seed",
        1,
        "--workers",
        1,
        "--out",
        out1,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("sweep: 3 points (3 stable) on in process (1 workers)")
    for seed, out in ((1, out1b), (2, out2)):  # the same parser and runner in this process
        argv = ["sweep", str(KIM), "--gains", str(gains), *_vary_box(), "--samples", "3"]
        assert main([*argv, "--seed", str(seed), "--workers", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    f1, f1b, f2 = (pd.read_parquet(p) for p in (out1, out1b, out2))
    pd.testing.assert_frame_equal(f1, f1b, check_exact=True)
    names = [n for n, *_ in BOX]
    assert list(f1.columns) == [*names, *METRICS, "error"]
    assert f1[names].to_dict("records") == sample_points(BOX, 3, 1)
    assert f2[names].to_dict("records") == sample_points(BOX, 3, 2)
    for name, lo, hi in BOX:
        assert f1[name].between(lo, hi).all() and f2[name].between(lo, hi).all()
        assert set(f1[name]).isdisjoint(f2[name])  # another seed draws other points
    # every Parquet row is evaluate_point of its point, and the hunt grows with the friction level
    data = example_data("kim_flexible_joint")
    for row in f1.to_dict("records"):
        direct = evaluate_point(data, g, {n: row[n] for n in names})
        assert {k: row[k] for k in (*METRICS, "error")} == {k: direct[k] for k in (*METRICS, "error")}
    assert (f1["error"] == "").all() and f1["stable"].all()
    by_friction = f1.sort_values("friction_scale")["limit_cycle_amplitude"].to_numpy()
    assert (by_friction[1:] > by_friction[:-1]).all()


@pytest.mark.slow
def test_friction_scale_grid_pinned(eq11, tmp_path):
    """The nominal point is verify's run of eq (11) (test_verdicts); half and 1.5 times the Coulomb
    levels scale the hunt with the level (a Coulomb cycle is homogeneous in F, here within 0.5 %)."""
    gains, _ = eq11
    out = tmp_path / "g.parquet"
    res = run_cli(
        "sweep", KIM, "--gains", gains, "--vary", "friction_scale=0.5:1.5:3", "--workers", 1, "--out", out
    )
    assert res.returncode == 0, res.stderr
    f = pd.read_parquet(out)
    assert f["friction_scale"].tolist() == [0.5, 1.0, 1.5]
    amp = f["limit_cycle_amplitude"].to_numpy()
    assert amp == pytest.approx([0.009601206, 0.01911467, 0.02863896], rel=1e-6)
    assert amp / amp[1] == pytest.approx([0.5, 1.0, 1.5], rel=5e-3)
    assert f["overshoot"].to_numpy() == pytest.approx([0.3089309, 0.3357082, 0.3618911], rel=1e-6)
    assert f["peak_effort"].to_numpy() == pytest.approx([0.3967212, 0.5011433, 0.6060700], rel=1e-6)
    assert f["steady_state_error"].to_numpy() == pytest.approx(
        [1.837279e-4, 4.859436e-4, 1.113579e-3], rel=1e-5
    )


@pytest.mark.slow
def test_scheduler_run_equals_the_local_run(eq11, tmp_path, capsys):
    from distributed import LocalCluster

    from servosynth.cli import main

    gains, _ = eq11
    vary = ["--vary", "friction_scale=0.5:1.5:2", "--vary", "load_inertia_scale=0.8:1.2:2"]
    local, remote = tmp_path / "local.parquet", tmp_path / "dask.parquet"
    assert main(["sweep", str(KIM), "--gains", str(gains), *vary, "--workers", "1", "--out", str(local)]) == 0
    capsys.readouterr()
    with LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        res = run_cli("sweep", KIM, "--gains", gains, *vary, "--scheduler", address, "--out", remote)
    assert res.returncode == 0, res.stderr
    assert f"on dask {address} (2 workers)" in res.stdout
    a, b = pd.read_parquet(local), pd.read_parquet(remote)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert len(b) == 4 and (b["error"] == "").all()
    assert b["limit_cycle_amplitude"].to_numpy() == pytest.approx(
        [0.009723381, 0.009664764, 0.02969381, 0.02952339], rel=1e-6
    )


# ------------------------------------------------------------------------------ the robot factors


@pytest.fixture(scope="module")
def kang_gains(cli_design):
    _, res, path = cli_design("kang_scara")
    # the design's gains, though its sampled loop at T = 8 ms is unstable (test_verdicts)
    assert res.returncode == 1 and "stable: the sampled loop" in res.stderr, res.stderr
    return json.loads(path.read_text())


@pytest.mark.slow
def test_kang_payload_point_is_the_loaded_verify_run(kang_gains):
    """payload = the spec's largest (6.81 kg) is verify's loaded run: it oscillates, same peak torque."""
    row = evaluate_point(light_example("kang_scara"), kang_gains, {"payload": 6.81})
    assert row["error"] == "" and row["stable"] is False
    assert row["peak_effort"] == pytest.approx(87.22256, rel=1e-5)  # test_verdicts: max |τ1| of that run
    assert row["overshoot"] == pytest.approx(0.1495258, rel=1e-5)
    assert row["steady_state_error"] == pytest.approx(0.09877396, rel=1e-5)
    assert row["limit_cycle_amplitude"] == pytest.approx(0.04513620, rel=1e-5)


@pytest.mark.slow
def test_kang_mu_scale_points(kang_gains):
    """Half the parasitic time constants: at rest, lower torque than at 1 μ (57.17 N·m, test_verdicts);
    twice: the delayed digital loop (spectral radius 1.0025 at 1 μ) diverges."""
    data = light_example("kang_scara")
    half = evaluate_point(data, kang_gains, {"mu_scale": 0.5})
    assert half["error"] == "" and half["stable"] is True
    assert half["peak_effort"] == pytest.approx(50.76743, rel=1e-5)
    assert half["overshoot"] == pytest.approx(0.01925576, rel=1e-5)
    assert half["steady_state_error"] == pytest.approx(0.02839476, rel=1e-5)
    double = evaluate_point(data, kang_gains, {"mu_scale": 2.0})
    assert double["error"] == "" and double["stable"] is False
    assert all(math.isnan(double[k]) for k in METRICS[1:])  # diverged: no metrics


@pytest.mark.slow
def test_nikolic_payload_point(cli_design):
    """A 2 kg tool load (the robot's own m_t is 2.5 kg): the PDF step overshoots less than verify's
    forward run (9.77 % at 2.5 kg, test_verdicts), saturated, and comes to rest."""
    _, _, path = cli_design("nikolic_rzryry")
    g = json.loads(path.read_text())
    data = light_example("nikolic_rzryry")
    row = evaluate_point(data, g, {"payload": 2.0})
    assert row["error"] == "" and row["stable"] is True
    assert row["overshoot"] == pytest.approx(0.08337180, rel=1e-5)
    assert row["peak_effort"] == 1.0  # |M| reaches M_max: saturated
    assert row["limit_cycle_amplitude"] < 1e-9 and row["steady_state_error"] < 1e-9  # at rest on q1
    nominal = evaluate_point(data, g, {"payload": 2.5})
    assert nominal["overshoot"] == pytest.approx(0.09773719, rel=1e-5)  # verify's forward PDF run
