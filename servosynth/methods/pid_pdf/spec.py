"""The ``method:`` and ``paper:`` sections of a ``pid_pdf`` spec (Nikolić and Milivojević's design)."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, PositiveFloat

from servosynth.spec_base import StrictModel


class SinusoidSpec(StrictModel):
    amplitude: float = Field(np.pi / 12, gt=0, description="rad")
    omega: float = Field(2 * np.pi, gt=0, description="rad/s")
    t_final: float = Field(3.0, gt=0, description="s")


class PidPdfSpec(StrictModel):
    """PID by pole placement (eqs 14-19) and PDF (eqs 23-29) per joint; K_I by bisection."""

    kind: Literal["pid_pdf"]
    step: float = Field(1.0, gt=0, description="design step, rad")
    zeta: float = Field(1.0, gt=0, description="PID damping at J_ef max")
    p3_factor: float = Field(6.0, gt=0, description="p3 = p3_factor ζ ω_n")
    K_theta: float = Field(1.0, gt=0, description="potentiometer constant, V/rad")
    theta_d_max: float = Field(np.pi / 2, gt=0, description="largest step for eq (27), rad")
    K_D1_factor: float = Field(8.0, gt=0, description="c of K_D1 = c M_max R / (K_i θ_d max)")
    zeta_i: float = Field(0.707, gt=0, description="inner-loop damping, eq (28)")
    overshoot_tol: float = Field(1e-3, ge=0, description="'no overshoot' limit, fraction of the step")
    schedule_steps: list[PositiveFloat] = Field(
        default_factory=lambda: [0.25, 0.5, 0.75, 1.0, 1.25, 1.5], min_length=1, description="rad"
    )
    gravity_feedforward: bool = False
    gripper: bool = Field(True, description="also design joint 4 (gripper segment) for PDF")
    sinusoid: SinusoidSpec = Field(default_factory=SinusoidSpec)
    t_final: float = Field(15.0, gt=0, description="coupled step simulations, s")
    coupled_K_I_with_gripper: bool = Field(
        True, description="run that sweep on the robot with the gripper segment (the Table 2 setting)"
    )
    coupled_schedule_steps: list[PositiveFloat] | None = Field(
        None, min_length=1, description="verify: K_I schedule on the coupled robot at these steps, rad (slow)"
    )
    nlp_cross_check: bool = Field(True, description="also solve the K_I problem as a CasADi NLP")
    coupled_K_I: bool = Field(
        True, description="refine K_I of joints 1-3 by bisection on the coupled robot's step (one sweep)"
    )


class GainLists(StrictModel):
    """Section 3's PID gains, one per joint (joints 1-3)."""

    K_P: list[PositiveFloat] | None = Field(None, max_length=3)
    K_I: list[PositiveFloat] | None = Field(None, max_length=3)
    K_D: list[PositiveFloat] | None = Field(None, max_length=3)


class PdfLists(StrictModel):
    """Table 2's PDF gains, one per joint (joint 4 is the gripper segment)."""

    K_I: list[PositiveFloat] | None = Field(None, max_length=4)
    K_D1: list[PositiveFloat] | None = Field(None, max_length=4)
    K_D2: list[PositiveFloat] | None = Field(None, max_length=4)


class PidPdfTolerances(StrictModel):
    pid: float = Field(0.02, gt=0, description="relative, PID gains and ω_n")
    pdf_K_D: float = Field(0.02, gt=0, description="relative, PDF K_D1 and K_D2")
    pdf_K_I_joints_1_4: float = Field(0.10, gt=0, description="relative, PDF K_I of the joints it holds")
    pdf_K_I_joints: list[Annotated[int, Field(ge=1, le=4)]] = Field(
        default_factory=lambda: [1, 4],
        description="joints (1-based) whose PDF K_I is held to the tolerance; the others are shown for "
        "information (see examples/nikolic_rzryry.md)",
    )


class PidPdfPaper(StrictModel):
    """Values Nikolić and Milivojević print: section 3's PID gains and ω_n, Table 2's PDF gains, per joint."""

    omega_n: list[PositiveFloat] | None = Field(None, max_length=3, description="rad/s, per joint")
    pid: GainLists = Field(default_factory=GainLists)
    pdf: PdfLists = Field(default_factory=PdfLists)
    tolerances: PidPdfTolerances = Field(default_factory=PidPdfTolerances)
