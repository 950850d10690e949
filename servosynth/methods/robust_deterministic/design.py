"""The ``robust_deterministic`` design: the law's structure (continuous or digital) and Kang's results."""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field

from servosynth.design import Design, Record, Structure

GAIN_NAMES = ("gamma1", "epsilon", "rho", *(f"Kbar_{i}{j}" for i in (1, 2) for j in (1, 2, 3, 4)))
"""The law's gains: γ1, ε, ρ of the robust term and the 2×4 ``Kbar`` of the computed torque."""

Interval = list[float | None]
"""``[low, high]``; ``high`` None for an unbounded interval."""


class KangStructure(Structure):
    """The law's structure: continuous (``sample_time`` None) or digital at ``sample_time`` (s) with the
    command held ``computational_delay`` (s) after each sample."""

    sources: ClassVar[dict[str, tuple[str, str]]] = {
        "sample_time": ("sample_time", "s"),
        "computational_delay": ("method.computational_delay", "s"),
    }

    sample_time: float | None = Field(None, gt=0)
    computational_delay: float = Field(0.0, ge=0)

    @property
    def gain_names(self) -> tuple[str, ...]:
        return GAIN_NAMES


class Condition(Record):
    """An assumption or condition of the theory: whether it holds, by what margin, and how it was judged."""

    holds: bool
    margin: float | None
    detail: str = ""


class RhoBound(Record):
    """The bound (3.12) on ρ with the Lyapunov P and with the LMI's P."""

    lyapunov: float | None
    lmi: float | None


class MuStar(Record):
    """μ*, the largest parasitic time scale that keeps the loop stable, three ways (s, or units of μ):
    the theory's bound, the linear loop (ρ = 0 and ρ linearised), and a bracket by simulation."""

    bound: float | None
    linear: float | None
    linear_at: dict[str, float] | None = None
    linear_with_rho_linearised: float | None
    simulation: list[float] | None

    omit_if_none: ClassVar[frozenset[str]] = frozenset({"linear_at"})


class KangDesign(Design):
    """Kang's design: the Riccati solution, the γ-sets, the ρ bound, μ* three ways, the assumptions
    and conditions of the theory and, with a sample time, the spectral radii of the digital loop.

    Attributes
    ----------
    structure : KangStructure
    riccati_K, riccati_residual
        The solution of eq (3.7) and its residual.
    beta, B_o, inertia_eigenvalue_range
        The inertia bounds (β of Assumption 3, the nominal B_o, the range of M(θ)'s eigenvalues, kg·m²).
    Gamma_1, Gamma_2, Gamma_star
        The γ-sets Γ1, Γ2 (a union of intervals) and Γ* = Γ1 ∩ Γ2.
    rho_bound, rho_lmi_solver
    mu : float
        The arm's parasitic time scale, s.
    mu_star, mu_star_in_units_of_mu, mu_bound_constants, mu_star_simulation_runs
    assumptions, conditions : dict of str to Condition
    alphas : dict
        The α constants of Assumption 3 and their notes.
    digital : dict of str to float or None
        Spectral radii of the sampled linear loop (worst frozen configuration); None without a sample
        time.
    parasitics : str
        How the parasitic blocks are modelled.
    """

    method: Literal["robust_deterministic"] = "robust_deterministic"
    structure: KangStructure
    riccati_K: list[list[float]]
    riccati_residual: float
    beta: float
    B_o: float
    inertia_eigenvalue_range: list[float]
    Gamma_1: Interval
    Gamma_2: list[Interval]
    Gamma_star: list[Interval]
    rho_bound: RhoBound
    rho_lmi_solver: dict[str, Any] | str | None
    mu: float
    mu_star: MuStar
    mu_star_in_units_of_mu: MuStar
    mu_bound_constants: dict[str, Any]
    mu_star_simulation_runs: list[list[Any]]
    assumptions: dict[str, Condition]
    conditions: dict[str, Condition]
    alphas: dict[str, float | str | None]
    digital: dict[str, float | None] | None
    parasitics: str
