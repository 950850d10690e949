"""Delayed-output gains that meet step, stability and limit-cycle requirements at every plant of a set.

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints", designs
for the maximum load inertia, asks for settling within 5 s and overshoot below 20 % (section III)
and then readjusts three gains by hand against the describing function's limit cycle (section IV,
Table 1). Here all of it is one NLP over the gains ``K`` of eq (7):

    minimise   max_i J_i(K)  (epigraph: t, J_i(K) <= t)   or   mean_i J_i(K)
    subject to, at every plant i of the set,
               rho(Acl_i(K)) <= rho_max                     (Jury/modulus rows, exact gradients)
               y_i,k <= 1 + overshoot                       k T <  settling time
               1 - band <= y_i,k <= 1 + band                 k T >= settling time
               M1_i(K) <= max_limit_cycle_amplitude         (hybrid describing function)

``J_i`` is the exact cost (8) of plant ``i`` (adjoint Stein equations: exact gradient and Hessian),
``y_i,k`` the samples of its linear closed-loop unit-step response (exact Jacobian and Hessian,
:mod:`.blocks`; sample-wise rows rather than a soft-max, so the limits hold exactly at the
samples), and ``M1_i`` the output amplitude of the predicted stable limit cycle (its gain
derivative by the implicit function theorem,
:func:`~servosynth.synthesis.describing_function.limit_cycle_sensitivity`). When IPOPT finds no
point meeting every row, an elastic problem (one slack per requirement and plant, in units of its
limit) finds the best compromise, and its multipliers name the requirement that makes the design
impossible (:mod:`.diagnosis`). :meth:`PlantSetProblem.pareto` traces cost against the worst
predicted ``M1`` by the epsilon-constraint method, warm-started point to point.

Modules: :mod:`.plant_set` (the plants), :mod:`.constraints` (the limits), :mod:`.figures` (the
linear loop's step figures and margins), :mod:`.blocks` (the NLP rows), :mod:`.problem` (the
problem and its solve), :mod:`.results` and :mod:`.diagnosis` (what the solve returns and why).
"""

from servosynth.synthesis.plant_set_design.blocks import BACK_OFF
from servosynth.synthesis.plant_set_design.constraints import DesignConstraints
from servosynth.synthesis.plant_set_design.diagnosis import ACTIVE_TOL
from servosynth.synthesis.plant_set_design.figures import input_loop_margins, step_figures
from servosynth.synthesis.plant_set_design.plant_set import PlantSet
from servosynth.synthesis.plant_set_design.problem import PlantSetProblem
from servosynth.synthesis.plant_set_design.results import (
    Binding,
    ParetoFront,
    ParetoPoint,
    PlantReport,
    PlantSetResult,
    RequirementCheck,
)

__all__ = [
    "ACTIVE_TOL",
    "BACK_OFF",
    "Binding",
    "DesignConstraints",
    "ParetoFront",
    "ParetoPoint",
    "PlantReport",
    "PlantSet",
    "PlantSetProblem",
    "PlantSetResult",
    "RequirementCheck",
    "DesignConstraints",
    "input_loop_margins",
    "step_figures",
]
