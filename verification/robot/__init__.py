"""Simulation of multi-joint nonlinear robots: rigid-body dynamics, sticking Coulomb friction, stiff
parasitic actuator/sensor blocks, torque saturation, continuous or sampled (ZOH + delay) controllers.

:func:`simulate_robot` is the entry point; it returns a :class:`RobotSolution`. Integration strategies
(``solver=``) carry their own behaviour: :class:`Cvodes`, CasADi's CVODES on the loop built
symbolically (exact Jacobians), the default where the loop traces; :class:`ScipyImplicit`, scipy's
``Radau`` (Radau IIA, order 5) or ``BDF`` on the Python right-hand side with a finite-difference
Jacobian reused across restarts, the general fallback and the tight-tolerance reference. Both are
driven piece by piece between ZOH updates, reference kinks and friction events; the friction model is
exact and hybrid (:mod:`.loop`). References are those of :mod:`servosynth.verification.references`
with one value per joint. Kang, Horowitz & Leitmann, "Robust Deterministic Control for Robotic
Manipulators with Uncertainties" (the SCARA, parasitic dynamics, mu*) and Nikolic & Milivojevic,
"Application of Pseudo-Derivative Feedback in Industrial Robots Controllers" (DC-motor joints,
saturation, gravity) are the two users this is built for.

Modules: :mod:`.driver` (break times, friction-mode decisions), :mod:`.loop` (right-hand side and
modes), :mod:`.realisation` (parasitic blocks as state space), :mod:`.strategy` (what the driver asks of
a strategy), :mod:`.scipy_backend`, :mod:`.cvodes_backend` and :mod:`.cvodes_loop` (the strategies),
:mod:`.solution` (the result).
"""

from servosynth.verification.robot.cvodes_backend import Cvodes
from servosynth.verification.robot.driver import simulate_robot
from servosynth.verification.robot.realisation import siso_state_space
from servosynth.verification.robot.scipy_backend import ScipyImplicit
from servosynth.verification.robot.solution import RobotSolution

__all__ = ["Cvodes", "RobotSolution", "ScipyImplicit", "simulate_robot", "siso_state_space"]
