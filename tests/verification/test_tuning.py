"""Automatic readjustment of the delayed-output gains against the predicted friction limit cycle."""

from functools import lru_cache
from pathlib import Path

import control
import numpy as np
import pytest
import yaml

from servosynth.plants import kim_flexible_joint
from servosynth.synthesis.delayed_output import DelayedOutputController, DelayedOutputStructure, augment
from servosynth.verification.tuning import evaluate_gains, readjust_gains, simulated_limit_cycle

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def table1() -> dict:
    return yaml.safe_load((EXAMPLES / "kim_flexible_joint.yaml").read_text())["paper"]["table1"]


def controller(gains: dict) -> DelayedOutputController:
    return DelayedOutputController.from_dict(DelayedOutputStructure(T=0.05), gains)


@lru_cache(maxsize=1)
def readjusted():
    return readjust_gains(kim_flexible_joint(), controller(table1()["L1"]["gains"]), simulate=True)


def test_step_metrics_match_python_control_step_info():
    plant = kim_flexible_joint()
    ctrl = controller(table1()["L2"]["gains"])
    s = ctrl.structure
    loop = augment(*plant.discretize(s.T), plant.C, s)
    Acl = loop.closed_loop(ctrl.gains)
    sysd = control.ss(Acl, loop.Br.reshape(-1, 1), loop.C.reshape(1, -1), 0, s.T)
    info = control.step_info(sysd, T=np.arange(0, 30, s.T), SettlingTimeThreshold=0.02)
    m = evaluate_gains(plant, ctrl, horizon=30.0)
    # r enters with gain -T through xi_m; python-control sees the same loop with the step in Br
    assert m.overshoot == pytest.approx(info["Overshoot"] / 100, abs=1e-9)
    # ours interpolates the band exit between samples; python-control reports a sample time
    assert abs(m.settling_time - info["SettlingTime"]) <= s.T


@pytest.mark.slow
def test_readjustment_shrinks_predicted_and_simulated_limit_cycle():
    res = readjusted()
    assert res.success, res.status
    assert res.free == ("K1", "K5", "K6")
    # untouched gains stay at eq (11)
    for k in ("K2", "K3", "K4"):
        assert res.gains[k] == res.initial_gains[k]
    # the constraints hold at the result (the start, eq (11), overshoots the 20 % limit)
    assert res.before.overshoot > res.overshoot_max
    assert res.after.spectral_radius <= res.max_spectral_radius + 1e-9
    assert res.after.overshoot <= res.overshoot_max + 1e-9
    assert res.after.settling_time <= res.settling_time_max
    assert res.active_constraints  # the optimum sits on a constraint boundary
    assert res.predicted_after < res.predicted_before
    # confirmed by the sticking-friction simulation of the 0.2 V step
    assert res.simulated_before.present
    assert res.simulated_after.amplitude < res.simulated_before.amplitude


@pytest.mark.slow
def test_readjustment_beside_paper_L3():
    """Automatic vs the paper's hand-tuned L3 (eq (18)) on the same criteria."""
    res = readjusted()
    plant = kim_flexible_joint()
    L3 = evaluate_gains(plant, controller(table1()["L3"]["gains"]))
    # on the describing-function criterion the automatic design is at least as good as L3 ...
    assert res.predicted_after <= L3.M1
    # ... while keeping the stability margin that L3 gives up
    assert L3.spectral_radius > res.max_spectral_radius >= res.after.spectral_radius
    sim_L3 = simulated_limit_cycle(plant, controller(table1()["L3"]["gains"]))
    # both shrink the simulated hunting of eq (11) (the paper saw none for L3 on the real joint)
    assert sim_L3.amplitude < res.simulated_before.amplitude


def test_unstable_gains_are_reported_not_predicted():
    plant = kim_flexible_joint()
    m = evaluate_gains(
        plant, DelayedOutputController(DelayedOutputStructure(0.05), np.array([40.0, 0, 0, 0, 0, 0]))
    )
    assert m.spectral_radius >= 1 and m.predictions == () and m.M1 == 0.0
    assert np.isinf(m.settling_time)


@pytest.mark.slow
def test_readjustment_respects_a_given_margin_without_simulation():
    # a tighter margin than the default: the result must honour it
    res = readjust_gains(
        kim_flexible_joint(),
        controller(table1()["L1"]["gains"]),
        max_spectral_radius=0.95,
        simulate=False,
        n_restarts=1,
    )
    assert res.margin == "given" and res.simulated_after is None
    assert res.after.spectral_radius <= 0.95 + 1e-9
    assert res.predicted_after < res.predicted_before


def test_tuning_plot_returns_figure():
    import matplotlib

    matplotlib.use("Agg")
    res = readjust_gains(
        kim_flexible_joint(),
        controller(table1()["L1"]["gains"]),
        simulate=False,
        n_restarts=1,
        max_evaluations=40,
    )
    fig = res.plot(kim_flexible_joint(), DelayedOutputStructure(0.05))
    assert fig.axes and len(fig.axes[0].lines) >= 4
