"""Method ``pid_pdf``: PID by pole placement against pseudo-derivative feedback under torque saturation.

I. Ž. Nikolić, I. Milivojević, "Application of Pseudo-Derivative Feedback in Industrial Robots
Controllers", Facta Universitatis 2(8), 1998: per-joint PID (eqs 14-19) and PDF (eqs 23-29) on the
RzRyRy robot's DC-motor joints, PDF K_I limited by the motor torque saturation.

:mod:`.spec` holds the spec and paper sections, :mod:`.design` the design ``synth`` returns
(:class:`~.design.NikolicDesign`), :mod:`.method` the :class:`PidPdf` method and :mod:`.report` its
report sections.
"""

from servosynth.methods.pid_pdf.method import PidPdf

__all__ = ["PidPdf"]
