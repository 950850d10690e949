"""Describing functions (Coulomb friction, saturation, relay, backlash) and Kim's Table 1 predictions."""

from pathlib import Path

import control
import numpy as np
import pytest
import yaml

from servosynth.plants import KimParameters, kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure
from servosynth.synthesis.describing_function import (
    LAMBDA_STAR,
    backlash_df,
    coulomb_df,
    coulomb_df_time_domain,
    linear_part,
    predict_limit_cycles,
    relay_df,
    saturation_df,
)
from tests.support import units_off

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def table1() -> dict:
    return yaml.safe_load((EXAMPLES / "kim_flexible_joint.yaml").read_text())["paper"]["table1"]


def controller(gains: dict) -> DelayedOutputController:
    return DelayedOutputController.from_dict(DelayedOutputStructure(T=0.05), gains)


@pytest.mark.parametrize("lam", [0.3, 0.5, 0.536, 0.538, 0.6, 0.75, 0.9, 0.95, 0.98])
def test_coulomb_df_matches_time_domain_harmonic_fit(lam):
    # both sides of the corrected branch point lam* = 0.537; the two agree to 1e-14 (the notes say 1e-12)
    assert coulomb_df(1 / lam) == pytest.approx(coulomb_df_time_domain(1 / lam, n_periods=30), abs=1e-12)


def test_coulomb_df_branch_point_and_limits():
    assert LAMBDA_STAR == pytest.approx(0.5370, abs=1e-4)
    below, above = coulomb_df(1 / (LAMBDA_STAR * (1 - 1e-9))), coulomb_df(1 / (LAMBDA_STAR * (1 + 1e-9)))
    assert below == pytest.approx(above, abs=1e-6)
    assert coulomb_df(1e6) == pytest.approx(1.0 + 4j / (np.pi * 1e6), abs=1e-9)  # b ~ 4 lam/pi
    assert coulomb_df(1.0) == 0 and coulomb_df(0.5) == 0
    # printed small-lam branch a = 1 - lam^2 disagrees with the time response; a = 1 - 2 lam^2 agrees
    lam = 0.4
    assert coulomb_df_time_domain(1 / lam, n_periods=30).real == pytest.approx(1 - 2 * lam**2, abs=1e-4)
    # -1/N is single-valued in phase (the prediction's scan relies on it)
    N = coulomb_df(1 / np.linspace(0.01, 0.999, 400))
    assert np.all(np.diff(np.angle(N)) > 0) and np.all(np.diff(np.abs(N)) < 0)


def test_generic_dfs_match_python_control():
    A = np.array([0.3, 0.9, 1.5, 2.0, 4.0, 10.0])
    assert saturation_df(A, 1.5) == pytest.approx(
        control.describing_function(control.saturation_nonlinearity(1.5), A), rel=1e-12
    )
    numeric = control.describing_function(control.saturation_nonlinearity(1.5), A, try_method=False)
    assert saturation_df(A, 1.5) == pytest.approx(numeric.real, abs=1e-3)
    A = np.array([0.5, 1.2, 2.0, 5.0])
    for c in (0.0, 0.4):
        assert relay_df(A, 1.0, c) == pytest.approx(
            control.describing_function(control.relay_hysteresis_nonlinearity(1.0, c), A), rel=1e-12
        )
    relay = control.relay_hysteresis_nonlinearity(2.0, 0.0)
    numeric = control.describing_function(relay, A, try_method=False)
    assert relay_df(A, 2.0) == pytest.approx(numeric, rel=2e-3)
    A = np.array([0.35, 0.5, 1.2, 2.0, 5.0])
    assert backlash_df(A, 0.6) == pytest.approx(
        control.describing_function(control.friction_backlash_nonlinearity(0.6), A), rel=1e-12
    )
    assert backlash_df(0.2, 0.6) == 0


def test_linear_part_from_state_space_matches_closed_form():
    p = KimParameters()
    ctrl = controller(table1()["L1"]["gains"])
    w = np.geomspace(0.1, 60.0, 50)
    s = 1j * w
    zoh = (1 - np.exp(-s * ctrl.T)) / (s * ctrl.T)
    expected = (
        p.Kt * p.Kb / (p.R * p.Jm * s)
        + p.Ks * p.J / (p.n**2 * p.Jm * (p.J * s**2 + p.Ks))
        + p.Ka
        * p.Kt
        / p.R
        * zoh
        * ctrl.transfer(np.exp(s * ctrl.T))
        * p.Kp
        * p.Ks
        / (p.n * p.Jm * s**2 * (p.J * s**2 + p.Ks))
    )
    assert linear_part(kim_flexible_joint(), ctrl, w, cut="motor") == pytest.approx(expected, rel=1e-9)


# Our predictions (ω rad/s, M in motor volts, M1 V): a 2-D root solve to xtol 1e-13 from a 1500-point
# scan; a 6000-point scan lands on the same roots to 1e-13, so 1e-9 is the numerics' tolerance.
PREDICTED = {
    "L1": (1.8017279054, 0.9494412715, 0.039207078936),
    "L2": (1.6266674253, 0.9341332210, 0.023316565792),
    "L3": (1.3498467203, 0.9222230621, 0.014524616983),
}


@pytest.mark.parametrize("case", list(PREDICTED))
def test_table1_describing_function_prediction(case):
    ref = table1()[case]
    analysis = predict_limit_cycles(kim_flexible_joint(), controller(ref["gains"]), cut="motor")
    assert len(analysis) == 1 and len(analysis.stable) == 1, analysis.predictions
    pred = analysis.stable[0]
    assert pred.residual < 1e-12
    assert (pred.omega, pred.M_volts, pred.M1) == pytest.approx(PREDICTED[case], rel=1e-9)
    # unit bookkeeping: M is in N·m, M_volts = M R / Kt, and λ = F_m/M above λ* (stick-slip branch)
    p = KimParameters()
    assert pred.M == pytest.approx(pred.M_volts * p.Kt / p.R, rel=1e-12)
    assert pred.lam == pytest.approx(p.Fm / pred.M, rel=1e-12) and pred.lam > LAMBDA_STAR


def test_table1_describing_function_columns_against_the_paper():
    """Eight of the nine printed values are ours rounded; L3's M1 (0.01452, printed 0.014) is half a
    unit of its last digit off: it would print 0.015."""
    t = table1()
    for case, ours in PREDICTED.items():
        df = t[case]["describing_function"]
        off = [units_off(v, df[k]) for v, k in zip(ours, ("omega", "M_volts", "M1"), strict=True)]
        if case == "L3":
            assert off[2] == pytest.approx(0.525, abs=0.001)
            off = off[:2]
        assert max(off) <= 0.5, (case, off)


def test_readjustment_direction_of_table1():
    # the paper's hand tuning L1 -> L2 -> L3 shrinks the predicted amplitude and lowers omega
    t = table1()
    plant = kim_flexible_joint()
    preds = [
        predict_limit_cycles(plant, controller(t[c]["gains"]), cut="motor").stable[0]
        for c in ("L1", "L2", "L3")
    ]
    assert preds[0].M1 > preds[1].M1 > preds[2].M1
    assert preds[0].omega > preds[1].omega > preds[2].omega


def test_unknown_cut_is_an_error():
    with pytest.raises(ValueError, match="no friction element"):
        linear_part(kim_flexible_joint(), controller(table1()["L1"]["gains"]), 1.0, cut="gear_friction")


def test_plot_returns_figure():
    import matplotlib

    matplotlib.use("Agg")
    analysis = predict_limit_cycles(kim_flexible_joint(), controller(table1()["L1"]["gains"]), cut="motor")
    fig = analysis.plot()
    assert len(fig.axes[0].lines) >= 3


@pytest.mark.parametrize("case", ["L1", "L3"])
def test_limit_cycle_gain_sensitivity_matches_differences_of_the_prediction(case):
    from servosynth.synthesis.describing_function import limit_cycle_sensitivity

    gains = yaml.safe_load((EXAMPLES / "kim_flexible_joint.yaml").read_text())["paper"]["table1"][case][
        "gains"
    ]
    st = DelayedOutputStructure(0.05)
    c = DelayedOutputController.from_dict(st, gains)
    plant = kim_flexible_joint()
    s = limit_cycle_sensitivity(plant, c, predict_limit_cycles(plant, c, cut="motor")[0])
    for i in range(st.n_gains):
        h = 1e-5 * max(1.0, abs(c.gains[i]))
        up, dn = (
            predict_limit_cycles(
                plant, DelayedOutputController(st, c.gains + d * h * np.eye(6)[i]), cut="motor"
            )[0]
            for d in (1, -1)
        )
        assert s.dM1_dK[i] == pytest.approx((up.M1 - dn.M1) / (2 * h), rel=1e-6, abs=1e-9)
        assert s.domega_dK[i] == pytest.approx((up.omega - dn.omega) / (2 * h), rel=1e-6, abs=1e-8)


def test_a_cycle_at_the_end_of_the_friction_curve_is_found_for_every_nearby_controller():
    """The DC motor's predicted cycle sits at M/F - 1 ~ 1e-4, where hybr stalls at residuals of
    1e-10 to 1e-9 and used to drop the root for some gains 1e-8 away: the prediction must not
    flicker with the last digits of the gains."""
    import json

    from servosynth import methods
    from servosynth.spec import load_spec
    from servosynth.synthesis.describing_function import predict_limit_cycles
    from tests.support import ROOT

    spec = load_spec(ROOT / "examples" / "dc_motor_servo.yaml")
    gains = json.loads((ROOT / "examples" / "discrepancy" / "dc_motor_gains.json").read_text())["gains"]
    method, plant = methods.get(spec.method.kind), spec.plant.build()
    rng = np.random.default_rng(0)
    found = []
    for scale in (1e-8, 1e-4, 1e-3):
        for _ in range(20):
            g = {k: v * (1 + scale * rng.standard_normal()) for k, v in gains.items()}
            found.append(len(predict_limit_cycles(plant, method.controller(spec, g), cut="bearing")))
    assert found == [1] * 60
