"""Robust deterministic control of a singularly perturbed robot model (Kang, Horowitz, Leitmann).

C. G. Kang, R. Horowitz, G. Leitmann, "Robust Deterministic Control for Robotic Manipulators with
Uncertainties": singular-perturbation form (3.2)-(3.4) built from the rigid arm and its parasitic
actuator/sensor blocks (4.19)-(4.26), B_o and β of eq (4.28), Riccati eq (3.7), Assumptions 1-4, the sets
Γ1, Γ2, Γ* (Γ2 exactly, from eigenvalue crossings), the ρ bound of eq (3.12) (Lyapunov P, and the least
conservative P from an LMI), μ* of the linear part by eigenvalues, a sufficient μ bound from Khalil's
composite-Lyapunov theorem, the control law (3.8)-(3.11) and its ZOH version with computational delay.

State ordering: slow x = [θd1-θ1, θd2-θ2, ωd1-ω1, ωd2-ω2] as in eq (4.13) (all position errors, then all
velocity errors), so the paper's Q = diag(q1, q2, q3, q4) weighs (θ1, θ2, ω1, ω2) errors. Fast
y = [position sensors (joint 1, 2), velocity sensors (joint 1, 2), actuators (joint 1, 2)]; the prefilters
G_θd, G_ωd are taken equal to the sensor models ("a convenient factor" of G_θ, G_ω: the whole of it), so
ΔG = 0 and the prefilter-mismatch states y_θ̂, y_ω̂ of (4.23)-(4.24) are absent. Each parasitic block is
normalised by the arm's μ: ``μ ẏ_i = Fn_i (y_i + Fn_i^-1 bn_i w_i)`` so F = diag(Fn_i), A21 and B2 are
the blocks' ``Fn^-1 bn``.

Modules: :mod:`.model` (the singular-perturbation form and the inertia bound), :mod:`.loop` (Riccati
and the linear closed loop), :mod:`.stable_intervals` (exact stability intervals, for Γ2 and μ*),
:mod:`.bounds` (ρ and μ bounds), :mod:`.control_law` (the law and its controllers) and
:mod:`.design_procedure` (section 3 as one call, :func:`design`).
"""

from servosynth.synthesis.robust_deterministic.bounds import (
    khalil_mu_bound,
    linear_mu_star,
    rho_bound_lmi,
    rho_bound_lyapunov,
)
from servosynth.synthesis.robust_deterministic.control_law import (
    ControlLaw,
    RobustDeterministicController,
    SampledRobustDeterministicController,
    continuous_controller,
    sampled_controller,
)
from servosynth.synthesis.robust_deterministic.design_procedure import (
    AssumptionCheck,
    RobustDeterministicDesign,
    design,
)
from servosynth.synthesis.robust_deterministic.loop import (
    F_tilde,
    closed_loop_blocks,
    full_loop,
    riccati,
    sampled_spectral_radius,
)
from servosynth.synthesis.robust_deterministic.model import (
    InertiaBound,
    SingularPerturbationForm,
    frozen_forms,
    inertia_bound,
    singular_perturbation_form,
)
from servosynth.synthesis.robust_deterministic.stable_intervals import intersect, stable_intervals

__all__ = [
    "AssumptionCheck",
    "ControlLaw",
    "F_tilde",
    "InertiaBound",
    "RobustDeterministicController",
    "RobustDeterministicDesign",
    "SampledRobustDeterministicController",
    "SingularPerturbationForm",
    "closed_loop_blocks",
    "continuous_controller",
    "design",
    "frozen_forms",
    "full_loop",
    "inertia_bound",
    "intersect",
    "khalil_mu_bound",
    "linear_mu_star",
    "rho_bound_lmi",
    "rho_bound_lyapunov",
    "riccati",
    "sampled_controller",
    "sampled_spectral_radius",
    "singular_perturbation_form",
    "stable_intervals",
]
