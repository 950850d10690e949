"""μ* of the Fig. 5 design by nonlinear simulation (pick-and-place, stick-slip friction, parasitics).

A run is unstable when it diverges or still moves in the final dwell (verification/kang.py). The rms
joint velocities of an oscillating run depend on the integration tolerance: rtol 1e-6 (used) and
1e-8 differ by 2 %, hence 5 % below.
"""

import re

import numpy as np
import pytest

from tests.support import example

PAPER = example("kang_scara")["paper"]


def _rms(reason: str) -> float:
    return float(re.search(r"rms joint velocity ([\d.e+-]+) rad/s", reason).group(1))


@pytest.mark.slow
def test_mu_star_bisection_brackets_the_butterworth_loop_between_5_and_5_23_mu(kang_mu_star):
    r = kang_mu_star
    assert r.stable_at == 5.0 and r.unstable_at == pytest.approx(np.sqrt(5.0 * np.sqrt(30.0)), rel=1e-12)
    assert r.mu_bracket == pytest.approx((5.0 * PAPER["mu"], 5.2332 * PAPER["mu"]), rel=1e-4)
    runs = {round(k, 4): (bad, why) for k, bad, why, _ in r.runs}
    assert set(runs) == {5.0, 5.4772, 5.2332}
    assert not runs[5.0][0] and runs[5.4772][0] and runs[5.2332][0]
    # both unstable runs oscillate (friction cannot stop them) rather than diverge
    assert _rms(runs[5.2332][1]) == pytest.approx(2.68, rel=0.05)
    assert _rms(runs[5.4772][1]) == pytest.approx(3.72, rel=0.05)


@pytest.mark.slow
def test_the_papers_points_with_the_butterworth_surrogate(kang_task_run):
    # the paper: stable at 2 μ (reproduced), unstable at 4 μ (not: 4 μ is at rest here, see
    # examples/kang_scara.md); at rest, friction holds both joints exactly still
    for k in (PAPER["mu_star_stable_scale"], PAPER["mu_star_unstable_scale"]):
        unstable, rms, _ = kang_task_run(float(k))
        assert not unstable and np.all(rms < 1e-12), k


@pytest.mark.slow
def test_worst_case_surrogate_is_unstable_at_the_papers_stable_point(kang_task_run):
    # every parasitic pole at −1/μ (the most phase lag the paper's statement allows): the Fig. 5 design
    # diverges at 2 μ, where the paper's simulation was stable; μ* lies between 0.70 μ (at rest) and
    # 0.7319 μ (oscillating); linear analysis gives 0.58 μ (law linearised at z = 0) and 1.29 μ (ρ = 0)
    unstable, rms, t_div = kang_task_run(float(PAPER["mu_star_stable_scale"]), "repeated")
    assert unstable and rms is None and t_div == pytest.approx(0.278, abs=0.005)
    unstable, rms, _ = kang_task_run(0.70, "repeated")
    assert not unstable and np.all(rms < 1e-12)
    unstable, rms, t_div = kang_task_run(0.7319, "repeated")
    assert unstable and t_div is None and rms[1] == pytest.approx(2.80, rel=0.05)
