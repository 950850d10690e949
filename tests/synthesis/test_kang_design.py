"""Kang, Horowitz, Leitmann SCARA: section 5 figures reproduced from the model (paper values in the YAML)."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from servosynth.plants.kang_scara import (
    MU_PAPER,
    KangScara,
    TransferFunction,
    butterworth_poles,
    surrogate_parasitics,
)
from servosynth.synthesis.robust_deterministic import (
    frozen_forms,
    full_loop,
    sampled_spectral_radius,
    stable_intervals,
)

EX = yaml.safe_load((Path(__file__).parents[2] / "examples" / "kang_scara.yaml").read_text())
PAPER = EX["paper"]


REPEATED = KangScara(parasitics=surrogate_parasitics(pattern="repeated"))


def _worst_form(robot=None):
    """The frozen form of the extended arm without payload, the worst configuration (kang_scara.md)."""
    ((_, _, s),) = frozen_forms(KangScara() if robot is None else robot, [0.0], [0.0])
    return s


def _mu_stars(kang_linear, which, surrogate="butterworth"):
    """Linear μ*/μ of the worst frozen form with ρ = 0 and with the law linearised at z = 0 (exact
    eigenvalue crossings; conftest.kang_linear computes them once per session)."""
    r = kang_linear(surrogate)[which]
    return r["lin"], r["rho"]


@pytest.fixture(scope="module")
def disc(kang_design):
    return kang_design("discrete_design", lmi=True)


@pytest.fixture(scope="module")
def cont(kang_design):
    return kang_design("continuous_design", lmi=True)


@pytest.mark.parametrize("pattern", ["butterworth", "repeated"])
def test_surrogate_blocks_realise_the_documented_filters(pattern):
    """What the design and the simulator use is the state-space realisation: its frequency response
    must be the documented filter of the paper's order with its slowest pole at real part −1/μ
    (closed forms, not the poles the blocks were built from): 1/(1 + jωμ)^n, or the Butterworth
    magnitude 1/(1 + (ω/ω_c)^2n) with ω_c sin(π/2n) = 1/μ."""
    mu = PAPER["mu"]
    par = surrogate_parasitics(pattern=pattern)
    orders = {"actuator": (1, 1), "position_sensor": (3, 3), "velocity_sensor": (7, 10)}  # the paper's
    w = np.concatenate([[0.0], np.logspace(-1, 1.5, 12) / mu])
    for kind, j, g in par.blocks():
        A, B, C, D = g.state_space()
        n = A.shape[0]
        assert n == orders[kind][j], (kind, j)
        G = np.array([(D + C @ np.linalg.solve(1j * x * np.eye(n) - A, B)).item() for x in w])
        if pattern == "repeated":
            assert G == pytest.approx((1 + 1j * w * mu) ** -n, rel=1e-9, abs=1e-14), (kind, j)
        else:
            wc = 1 / (mu * np.sin(np.pi / (2 * n)))
            assert abs(G) ** 2 == pytest.approx(1 / (1 + (w / wc) ** (2 * n)), rel=1e-9, abs=1e-14), (kind, j)
    assert par.mu == pytest.approx(mu, rel=1e-12) and MU_PAPER == mu


def test_repeated_surrogate_has_the_most_phase_lag_allowed():
    # every all-pole, unit-DC-gain block of order n with |Re λ| ≥ 1/μ lags at most n·atan(ωμ)
    mu = PAPER["mu"]
    w = np.logspace(-1, 2, 200) / mu
    rng = np.random.default_rng(0)
    for n in (1, 3, 7, 10):
        worst = TransferFunction.from_poles(np.full(n, -1.0 / mu))
        assert worst.phase_lag(w) == pytest.approx(n * np.arctan(w * mu), rel=1e-12)
        others = [TransferFunction.from_poles(butterworth_poles(n, 1.0 / mu))]
        for _ in range(20):
            k = n // 2 if n > 1 else 0
            sig = (1.0 + rng.exponential(2.0, n - k)) / mu
            pair = (1.0 + rng.exponential(2.0, k)) / mu + 1j * rng.exponential(3.0, k) / mu
            poles = np.concatenate([-sig[: n - 2 * k], -pair, -np.conj(pair)]) if k else -sig
            others.append(TransferFunction.from_poles(poles))
        for g in others:
            assert np.all(g.phase_lag(w) <= worst.phase_lag(w) + 1e-12)
            # the lag is the argument of the response (mod 2π): the factored sum is the continuous phase
            G = g.frequency_response(w)
            assert np.allclose(np.exp(-1j * g.phase_lag(w)), G / abs(G))


def test_stable_intervals_exact_on_known_family():
    # A(p) = [[0, 1], [-(p - 1), -(3 - p)]]: Hurwitz iff 1 < p < 3 (real crossing at 1, pair at ±j√2 at 3)
    A0 = np.array([[0.0, 1.0], [1.0, -3.0]])
    A1 = np.array([[0.0, 0.0], [-1.0, 1.0]])
    (iv,) = stable_intervals(A0, A1, 0.0, np.inf)
    assert iv == pytest.approx((1.0, 3.0), rel=1e-9)


def test_inertia_bound_and_gamma_star(disc):
    # B(θ) = M(θ)^-1 is extreme at the grid ends (θ2 = 0, payload 0 and 6.81 kg): a finer grid gives
    # the same bits, so B_o and β are exact
    assert disc.inertia.lambda_max == pytest.approx(11.97750297, rel=1e-9)
    assert disc.inertia.lambda_min == pytest.approx(0.1586863001, rel=1e-9)
    assert disc.inertia.B_o == pytest.approx(6.068094637, rel=1e-9)
    assert disc.inertia.beta == pytest.approx(0.9738490730, rel=1e-9)
    lo = disc.Gamma_star[0][0]
    assert disc.Gamma_1 == (
        pytest.approx(PAPER["discrete_design"]["gamma0"] / (1 - disc.inertia.beta)),
        np.inf,
    )
    assert lo == pytest.approx(4.971143080, rel=1e-9) and disc.Gamma_star == ((lo, np.inf),)
    assert disc.gamma1 > lo


def test_gamma_star_against_the_paper(disc):
    # the paper prints Γ* = (5.2, ∞): ours is 4.4 % lower, outside the printed digit (5.2 ± 0.05); it
    # needs β = 1 - γ0/5.2 = 0.975 where one scalar B_o over θ2 and the payload gives 0.97385
    paper = PAPER["Gamma_star_lower"]
    lo = disc.Gamma_star[0][0]
    assert abs(lo - paper) > 0.05 and lo / paper - 1 == pytest.approx(-0.0440, abs=5e-4)
    assert 1 - PAPER["discrete_design"]["gamma0"] / paper == pytest.approx(0.975, abs=1e-12)
    assert disc.inertia.beta == pytest.approx(0.975, abs=0.0012)


def test_gamma2_is_exact(disc):
    # the parasitic loop runs through the slow integrators, so F̃(γ) is block triangular: Γ2 = [0, ∞)
    assert disc.Gamma_2 == ((0.0, np.inf),)


EXPECTED_HOLDS = {
    "1(i) F stable": True,
    "1(ii) g2(·, μ=0) = 0": True,
    "2(i) (Ā, B̄) stabilizable": True,
    "2(ii) S − C A21 = I": True,
    "2(iii) C B2 = 0": True,
    "design Q symmetric positive definite": True,
    "design γ0 > 0 (λ(Ā) not in C⁻)": True,
    "3(iv) α1 + α3||B̄|| < λmin(QK⁻¹)/(2||K||^½||K⁻¹||^½)": True,
    "3 β < 1": True,
    "4 Γ* non-empty": True,
    "γ1 ∈ Γ*": True,
    "(3.12) 0 ≤ ρ < bound": False,  # the paper's ρ = 50 / 100 exceed it (reported, not an Assumption)
}


@pytest.mark.parametrize(
    "which, lyapunov, lmi, rhs_3iv, margin",
    [
        ("discrete_design", 2.3115600e-4, 0.1599879, 1.1595070e-3, 0.8288569),
        ("continuous_design", 1.3851413e-2, 0.6970986, 1.5887231e-3, 0.5028857),
    ],
)
def test_assumption_verdicts_and_the_failing_rho_bound(kang_design, which, lyapunov, lmi, rhs_3iv, margin):
    d = kang_design(which, lmi=True)
    assert {k: v.holds for k, v in d.assumptions.items()} == EXPECTED_HOLDS
    assert d.riccati_residual < 1e-9
    assert d.alphas["rhs_3iv"] == pytest.approx(rhs_3iv, rel=1e-6)
    assert d.assumptions["γ1 ∈ Γ*"].margin == pytest.approx(margin, rel=1e-6)
    # (3.12): Lyapunov P of the identity, and the best P by an LMI (clarabel, tolerance ~1e-8)
    assert d.rho_bound_lyapunov == pytest.approx(lyapunov, rel=1e-6)
    assert d.rho_bound_lmi == pytest.approx(lmi, rel=1e-4) and d.rho_lmi_info["status"] == "optimal"
    fail = d.assumptions["(3.12) 0 ≤ ρ < bound"]
    assert fail.margin == pytest.approx(d.rho_bound_lmi - d.rho, rel=1e-9)
    # the paper's ρ (50 discrete, 100 continuous) is 312 and 143 times the best bound
    assert d.rho / d.rho_bound_lmi == pytest.approx(d.rho / lmi, rel=1e-4)


@pytest.mark.parametrize(
    "which, k_lin, k_rho",
    [("continuous_design", 8.941412639, 3.992488531), ("discrete_design", 7.870379927, 6.496642298)],
)
def test_linear_mu_star_of_the_worst_frozen_configuration(kang_design, kang_linear, which, k_lin, k_rho):
    d = kang_design(which)
    got_lin, got_rho = _mu_stars(kang_linear, which)
    assert got_lin == pytest.approx(k_lin, rel=1e-8) and got_rho == pytest.approx(k_rho, rel=1e-8)
    # the crossing is where the eigenvalues say (a real-part sign change within ±1e-6 of it)
    As, Af = full_loop(_worst_form(), d.Kbar, d.linearised_gain)
    for k, stable in ((got_rho * (1 - 1e-6), True), (got_rho * (1 + 1e-6), False)):
        assert (np.linalg.eigvals(As + Af / (k * MU_PAPER)).real.max() < 0) == stable


def test_linear_mu_star_against_the_papers_bracket(kang_linear):
    # the paper: stable at 2 μ, unstable at 4 μ (simulation); the law linearised at z = 0 lies inside
    # that bracket, the linear part alone (ρ = 0) far above it
    k_lin, k_rho = _mu_stars(kang_linear, "continuous_design")
    assert PAPER["mu_star_stable_scale"] < k_rho < PAPER["mu_star_unstable_scale"] < k_lin


def test_stable_over_payload_range(cont, disc):
    pl = np.linspace(0.0, PAPER["payload_max"], 3)
    for s in (s for *_, s in frozen_forms(KangScara(), [0.0, np.pi / 2, np.pi], pl)):
        As, Af = full_loop(s, cont.Kbar, cont.linearised_gain)
        assert np.linalg.eigvals(As + Af / MU_PAPER).real.max() < 0
        assert sampled_spectral_radius(s, disc.Kbar, disc.gamma1, PAPER["discrete_design"]["sample_time"]) < 1


def test_digital_delay_finding(disc):
    # stable without the 3.8 ms delay, over the edge with it (the paper: "generally chatters"); exact
    # ZOH of the frozen loop, so the radii are pinned to round-off
    s = _worst_form()
    T, dl = PAPER["discrete_design"]["sample_time"], PAPER["discrete_design"]["computational_delay"]
    radius = {
        (g, delay): sampled_spectral_radius(s, disc.Kbar, gain, T, delay)
        for g, gain in (("gamma1", disc.gamma1), ("linearised", disc.linearised_gain))
        for delay in (0.0, dl)
    }
    assert radius == pytest.approx(
        {
            ("gamma1", 0.0): 0.9855184550,
            ("gamma1", dl): 1.0025032126,
            ("linearised", 0.0): 0.9855536684,
            ("linearised", dl): 1.1050930201,
        },
        rel=1e-9,
    )


def test_gamma_sets_do_not_depend_on_the_surrogate(disc, kang_design):
    # Γ1 = γ0/(1 − β) uses the rigid arm only; Γ2 is [0, ∞) because F̃(γ) is block triangular
    rep = kang_design("discrete_design", "repeated")
    assert rep.Gamma_1 == pytest.approx(disc.Gamma_1)
    assert rep.Gamma_2 == disc.Gamma_2 == ((0.0, np.inf),)
    assert np.array(rep.Gamma_star) == pytest.approx(np.array(disc.Gamma_star))


def test_worst_case_surrogate_contradicts_the_paper(kang_design, kang_linear):
    # with every parasitic pole at −1/μ the Fig. 5 design's linear loop is unstable below 2 μ (even
    # with ρ = 0), and its linearisation at z = 0 below the real arm's μ; the paper's arm ran at μ
    s_rep = _worst_form(REPEATED)
    k_lin, k_rho = _mu_stars(kang_linear, "continuous_design", "repeated")
    assert k_lin == pytest.approx(1.294318008, rel=1e-8) and k_rho == pytest.approx(0.5783039018, rel=1e-8)
    d_lin, d_rho = _mu_stars(kang_linear, "discrete_design", "repeated")
    assert d_lin == pytest.approx(1.183267963, rel=1e-8) and d_rho == pytest.approx(0.9771583883, rel=1e-8)
    assert k_rho < 1.0 < k_lin < PAPER["mu_star_stable_scale"]  # against the paper's stable 2 μ
    # and the digital design is unstable without the delay (the paper ran it on the arm)
    T = PAPER["discrete_design"]["sample_time"]
    drep = kang_design("discrete_design", "repeated")
    assert sampled_spectral_radius(s_rep, drep.Kbar, drep.gamma1, T) == pytest.approx(1.132733444, rel=1e-9)
