"""servosynth: optimisation-driven controller synthesis for robot joint servos."""

__version__ = "0.1.0"
