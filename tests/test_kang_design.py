"""Kang, Horowitz, Leitmann SCARA: section 5 figures reproduced from the model (paper values in the YAML)."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from plants.kang_scara import MU_PAPER, KangScara
from synthesis.robust_deterministic import (
    design,
    frozen_forms,
    full_loop,
    linear_mu_star,
    sampled_spectral_radius,
    stable_intervals,
)

EX = yaml.safe_load((Path(__file__).parents[1] / "examples" / "kang_scara.yaml").read_text())
PAPER = EX["paper"]


def _design(which, **kw):
    p = PAPER[which]
    return design(KangScara(), p["Q"], p["gamma0"], p["gamma1"], p["epsilon"], p["rho"], lmi=False, **kw)


@pytest.fixture(scope="module")
def disc():
    return _design("discrete_design")


@pytest.fixture(scope="module")
def cont():
    return _design("continuous_design")


def test_surrogate_mu_is_the_papers():
    assert KangScara().parasitics.mu == pytest.approx(PAPER["mu"], rel=1e-9)


def test_stable_intervals_exact_on_known_family():
    # A(p) = [[0, 1], [-(p - 1), -(3 - p)]]: Hurwitz iff 1 < p < 3 (real crossing at 1, pair at ±j√2 at 3)
    A0 = np.array([[0.0, 1.0], [1.0, -3.0]])
    A1 = np.array([[0.0, 0.0], [-1.0, 1.0]])
    (iv,) = stable_intervals(A0, A1, 0.0, np.inf)
    assert iv == pytest.approx((1.0, 3.0), rel=1e-9)


def test_gamma_star_lower_end_within_10_percent(disc):
    # Γ* = Γ1 ∩ Γ2 = (5.2, ∞) in the paper; Γ1 = γ0/(1 − β) with one scalar B_o over θ2 and payload
    lo = disc.Gamma_star[0][0]
    assert abs(lo - PAPER["Gamma_star_lower"]) / PAPER["Gamma_star_lower"] < 0.10
    assert np.isinf(disc.Gamma_star[-1][1])
    assert disc.gamma1 > lo


def test_gamma2_is_exact(disc):
    # the parasitic loop runs through the slow integrators, so F̃(γ) is block triangular: Γ2 = [0, ∞)
    assert disc.Gamma_2 == ((0.0, np.inf),)


def test_assumptions_hold_and_rho_bound_reported(disc):
    assert all(v.holds for k, v in disc.assumptions.items() if not k.startswith("(3.12)"))
    assert 0 < disc.rho_bound_lyapunov < np.inf
    assert disc.riccati_residual < 1e-9


def test_linear_mu_star_brackets_paper_with_rho_linearised(cont):
    # extended arm, no payload: the worst frozen configuration of the Fig. 5 design
    ((_, _, spf),) = frozen_forms(KangScara(), [0.0], [0.0])
    k_rho = linear_mu_star(spf, cont.Kbar, cont.linearised_gain) / MU_PAPER
    k_lin = linear_mu_star(spf, cont.Kbar, cont.gamma1) / MU_PAPER
    assert PAPER["mu_star_stable_scale"] < k_rho < k_lin
    As, Af = full_loop(spf, cont.Kbar, cont.linearised_gain)
    for k, stable in ((0.99 * k_rho, True), (1.01 * k_rho, False)):
        assert (np.linalg.eigvals(As + Af / (k * MU_PAPER)).real.max() < 0) == stable


def test_stable_over_payload_range(cont, disc):
    pl = np.linspace(0.0, PAPER["payload_max"], 3)
    for s in (s for *_, s in frozen_forms(KangScara(), [0.0, np.pi / 2, np.pi], pl)):
        As, Af = full_loop(s, cont.Kbar, cont.linearised_gain)
        assert np.linalg.eigvals(As + Af / MU_PAPER).real.max() < 0
        assert sampled_spectral_radius(s, disc.Kbar, disc.gamma1, PAPER["discrete_design"]["sample_time"]) < 1


def test_digital_delay_finding(disc):
    # stable without the 3.8 ms delay, at/over the edge with it (the paper: "generally chatters")
    ((_, _, s),) = frozen_forms(KangScara(), [0.0], [0.0])
    T, dl = PAPER["discrete_design"]["sample_time"], PAPER["discrete_design"]["computational_delay"]
    assert sampled_spectral_radius(s, disc.Kbar, disc.linearised_gain, T, 0.0) < 1
    assert sampled_spectral_radius(s, disc.Kbar, disc.linearised_gain, T, dl) > 1
