"""Method ``robust_deterministic``: Riccati-based robust control of the direct-drive SCARA (Kang et al.).

C. G. Kang, R. Horowitz, G. Leitmann, "Robust Deterministic Control for Robotic Manipulators with
Uncertainties": the Riccati design, the γ-sets Γ1, Γ2, Γ*, the bound on ρ, μ* (the largest parasitic
time scale that keeps the loop stable) three ways, and the digital version with computational delay.

:mod:`.spec` holds the spec and paper sections, :mod:`.design` the design ``synth`` returns
(:class:`~.design.KangDesign`), :mod:`.method` the :class:`RobustDeterministic` method and :mod:`.report`
its report sections.
"""

from servosynth.methods.robust_deterministic.method import RobustDeterministic

__all__ = ["RobustDeterministic"]
