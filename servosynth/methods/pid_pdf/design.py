"""The ``pid_pdf`` design: the joints the gains are for and Nikolić's per-joint PID and PDF tables."""

from __future__ import annotations

from typing import ClassVar, Literal

from servosynth.design import Design, Record, Structure


class NikolicStructure(Structure):
    """The joints a PID and a PDF law are designed for (the robot's, with the gripper joint when
    ``method.gripper``); gains are named ``<joint>.pid.K_P``, ``<joint>.pdf.K_I``, ..."""

    sources: ClassVar[dict[str, tuple[str, str]]] = {"joints": ("plant's joints (with method.gripper)", "")}

    joints: list[str]

    @property
    def gain_names(self) -> tuple[str, ...]:
        kinds = (("pid", ("K_P", "K_I", "K_D", "omega_n")), ("pdf", ("K_I", "K_D1", "K_D2")))
        return tuple(f"{n}.{c}.{k}" for n in self.joints for c, ks in kinds for k in ks)


class PidGains(Record):
    """Section 3's PID law of a joint (eqs 14-19): gains and the natural frequency ω_n (rad/s)."""

    K_P: float
    K_I: float
    K_D: float
    omega_n: float


class PdfGains(Record):
    """The PDF law of a joint (eqs 23-29)."""

    K_I: float
    K_D1: float
    K_D2: float


class NlpCrossCheck(Record):
    """The largest PDF K_I solved as a CasADi NLP: K_I, IPOPT's status and iterations, the active limit."""

    K_I: float | None
    status: str
    iterations: int | None
    active: str | None


class KIScheduleTable(Record):
    """PDF K_I over the step size (rad) and the overshoots with the fixed and the scheduled K_I."""

    steps_rad: list[float]
    K_I: list[float]
    limits: list[str]
    fixed_K_I_overshoot: list[float | None]
    scheduled_overshoot: list[float | None]


class StepFigures(Record):
    """Overshoot (fraction) and 2 % settling time (s) of a single-joint linear step."""

    overshoot: float | None
    settling_time_s: float | None


class NikolicJoint(Record):
    """One joint's design.

    Attributes
    ----------
    name, motor : str
    pid : PidGains
    pdf : PdfGains
    J_ef : list of float
        The effective inertia range over the design step, kg·m² (min, max).
    B_ef, b : float
        Effective viscous friction and the back-EMF damping, N·m·s/rad.
    pid_peak_torque_Nm : float
    pdf_K_I_limit : str
        What limits the PDF K_I (overshoot, saturation), on the coupled robot when refined there.
    pdf_K_I_nlp : NlpCrossCheck or None
    K_I_schedule : KIScheduleTable
    pdf_single_joint_K_I : float, optional
        The single-joint K_I before the coupled robot's refinement (absent without one).
    single_joint_linear : dict
        ``{"J_ef_max" | "J_ef_min": {"pid" | "pdf": StepFigures}}``.
    """

    omit_if_none: ClassVar[frozenset[str]] = frozenset({"pdf_single_joint_K_I"})

    name: str
    motor: str
    pid: PidGains
    pdf: PdfGains
    J_ef: list[float]
    B_ef: float
    b: float
    pid_peak_torque_Nm: float | None
    pdf_K_I_limit: str
    pdf_K_I_nlp: NlpCrossCheck | None
    K_I_schedule: KIScheduleTable
    pdf_single_joint_K_I: float | None = None
    single_joint_linear: dict[str, dict[str, StepFigures]]


class NikolicDesign(Design):
    """Nikolić and Milivojević's design: per joint the PID and PDF laws and their tables, and notes on
    the readings the reproduction takes."""

    method: Literal["pid_pdf"] = "pid_pdf"
    structure: NikolicStructure
    joints: list[NikolicJoint]
    notes: list[str]
