"""Method ``delayed_output_lq``: delayed-output digital tracking with error integrators (Kim, flexible joint).

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints". Works on
any SISO linear plant (the bundled flexible joint or a user's A, B, C): gains minimising the quadratic
cost (8) under a spectral-radius bound, the nonlinear sampled-data loop with sticking Coulomb friction
for verification, the hybrid describing function at every friction element, and the readjustment of
section IV (``tune-limit-cycle``).

:mod:`.spec` holds the spec and paper sections, :mod:`.design` the design ``synth`` returns
(:class:`~.design.KimDesign`), :mod:`.problems` the design problems a spec poses, :mod:`.method` the
:class:`DelayedOutputLQ` method, :mod:`.verify` the nonlinear loop's checks, :mod:`.tune` the
``tune-limit-cycle`` readjustment and :mod:`.report` its report sections.
"""

from servosynth.methods.delayed_output_lq.method import DelayedOutputLQ

__all__ = ["DelayedOutputLQ"]
