"""The shape of a design method: one class owning its spec section, synthesis, verification, sweeps, report.

In the spirit of cvxpy's solver interfaces (one module per solver, one base class), every method is a
subclass of :class:`Method` in a package of its own, registered by one line in
:mod:`servosynth.methods`. The command line, the report and the sweep ask the method; none of them
branches on its name. A subclass that lacks a part fails when the package is imported, naming the part.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from servosynth.design import Design, Gains, Structure
from servosynth.plant_specs.base import Factor
from servosynth.results import VerificationResult
from servosynth.spec_base import StrictModel

METRICS = ("stable", "limit_cycle_amplitude", "steady_state_error", "overshoot", "peak_effort")
"""The columns a sweep point reports (see :meth:`Method.evaluate_point`)."""


@dataclass(frozen=True)
class Command:
    """An extra command a method offers: ``servosynth NAME SPEC --gains FILE --out FILE``.

    The command line builds one subcommand per name from the registered methods' declarations.

    Attributes
    ----------
    name : str
        The subcommand, e.g. ``tune-limit-cycle``.
    help : str
        What it does, in one line (the command line's help).
    run : str
        Name of the method's ``run(spec, design) -> dict`` (``design`` as ``--gains`` gives it: a
        :class:`~servosynth.design.Design` or :class:`~servosynth.design.Gains`); the dict is the
        ``--out`` JSON (``success`` False and ``status`` saying why make the command exit 1).
    summary : str
        Name of the method's ``summary(result) -> str`` the command prints (default ``<run>_summary``).
    """

    name: str
    help: str
    run: str
    summary: str = ""

    @property
    def summary_name(self) -> str:
        return self.summary or f"{self.run}_summary"


@dataclass(frozen=True)
class SynthOption:
    """A ``synth`` flag that overrides a field of the method's spec section, e.g. ``--pareto N``.

    The flag's type and its valid range are the field's (its pydantic annotation and bounds).

    Attributes
    ----------
    field : str
        The field of the method's ``Spec``; the flag is ``--`` and the field with dashes.
    metavar : str
    help : str
        What the flag does, in one line.
    feature : str
        What a method without the flag lacks, for the refusal (``"Pareto front"``).
    """

    field: str
    metavar: str
    help: str
    feature: str

    @property
    def flag(self) -> str:
        return "--" + self.field.replace("_", "-")

    def type_in(self, spec_model) -> type:
        """The flag's value type: the field's annotation in the method's ``Spec``."""
        return spec_model.model_fields[self.field].annotation


_REQUIRED_ATTRS = ("kind", "Spec", "Design", "plants", "title")
_REQUIRED_METHODS = (
    "structure",
    "synth",
    "verify",
    "evaluate_point",
    "summary",
    "verify_summary",
    "report_sections",
)


class Method:
    """Base of every design method.

    Class attributes
    ----------------
    kind : str
        The ``method.kind`` tag of the spec.
    title : str
        The method and the paper it follows, for summaries and reports.
    Spec : type
        The pydantic model of the ``method:`` section (a StrictModel with ``kind: Literal[kind]``).
    Paper : type or None
        The pydantic model of the ``paper:`` section the report compares against (None: no paper).
    Design : type
        The method's :class:`~servosynth.design.Design` subclass (``method: Literal[kind] = kind``):
        what ``synth`` returns and its gains file reads back into.
    plants : tuple of str
        Plant ``model`` names this method accepts (a method may accept more by overriding
        :meth:`accepts`, e.g. every plant that builds a linear model).
    requirements : frozenset of str
        Names of the ``requirements:`` the method evaluates (others in a spec are an input error).
    commands : tuple of Command
        Extra commands the method offers (e.g. ``tune-limit-cycle``); the command line adds them.
    synth_options : tuple of SynthOption
        ``synth`` flags that override a field of the method's section (e.g. ``--pareto``).
    slow_sweep : bool
        A sweep point takes long (a robot task); the report skips the default sweep with ``--quick``.
    """

    kind: ClassVar[str]
    title: ClassVar[str]
    Spec: ClassVar[type[StrictModel]]
    Paper: ClassVar[type[StrictModel] | None] = None
    Design: ClassVar[type[Design]]
    plants: ClassVar[tuple[str, ...]]
    requirements: ClassVar[frozenset[str]] = frozenset()
    commands: ClassVar[tuple[Command, ...]] = ()
    synth_options: ClassVar[tuple[SynthOption, ...]] = ()
    slow_sweep: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for a in _REQUIRED_ATTRS:
            if not hasattr(cls, a):
                raise TypeError(f"method class {cls.__name__} lacks the class attribute {a!r}")
        for m in _REQUIRED_METHODS:
            if getattr(cls, m, None) is getattr(Method, m, None):
                raise TypeError(f"method class {cls.__name__} lacks {m}()")
        for c in cls.commands:
            for part in (c.run, c.summary_name):
                if not callable(getattr(cls, part, None)):
                    raise TypeError(f"method class {cls.__name__}: command {c.name!r} lacks {part}()")
        tag = cls.Spec.model_fields.get("kind")
        if tag is None or getattr(tag.annotation, "__args__", (None,))[0] != cls.kind:
            raise TypeError(f"method class {cls.__name__}: Spec needs kind: Literal[{cls.kind!r}]")
        if cls.Design.model_fields["method"].default != cls.kind:
            raise TypeError(
                f"method class {cls.__name__}: Design needs method: Literal[{cls.kind!r}] = {cls.kind!r}"
            )
        for o in cls.synth_options:
            if o.field not in cls.Spec.model_fields:
                raise TypeError(f"method class {cls.__name__}: synth option {o.flag} names no field of Spec")

    # -- spec -------------------------------------------------------------------------------------
    def accepts(self, plant_spec) -> str | None:
        """None when the method can design for this plant section, else why not (one clause)."""
        if plant_spec.model in self.plants:
            return None
        return f"it works with plant models {', '.join(self.plants)}"

    def check(self, spec) -> None:
        """Cross-field checks of a whole spec (raise ValueError with the field's dotted path)."""

    def sweep_factors(self, spec) -> dict[str, Factor]:
        """Named sweep factors the method adds to the plant's (e.g. a loop's sensor lag)."""
        return {}

    def structure(self, spec) -> Structure:
        """The controller structure the spec states (Kim: ``T``, ``h``, ``n_delays``, integrators).

        The one place a command reads it from the spec: a design carries it from ``synth`` on, and a
        gains file whose structure does not fit this one is refused.
        """

    def gain_names(self, spec) -> tuple[str, ...]:
        """The exact set of gain names this spec's controller takes (a gains file must match it)."""
        return self.structure(spec).gain_names

    def gains_of(self, spec, design) -> Design | Gains:
        """``design`` as a :class:`~servosynth.design.Design` or :class:`~servosynth.design.Gains`; a
        plain mapping of gains is taken with the spec's structure."""
        if isinstance(design, Mapping):
            return Gains(self.kind, self.structure(spec), {k: float(v) for k, v in design.items()})
        return design

    # -- computing ----------------------------------------------------------------------------------
    def synth(self, spec) -> Design:
        """Design the controller of ``spec``."""

    def verify(self, spec, design: Design | Gains) -> VerificationResult:
        """Simulate the nonlinear sampled-data loop of ``design`` and check the spec's requirements."""

    def evaluate_point(self, spec, design: Design | Gains, options: dict) -> dict[str, float]:
        """One sweep point: the :data:`METRICS` of ``spec`` (a point already applied) under ``design``.

        ``options`` holds the run options the point's factors set (e.g. a simulated payload).
        """

    def controller(self, spec, design: Design | Gains) -> Any:
        """The sampled-data controller (``T``, ``initial_state``, ``step``) a diagnosis replays, if any."""
        return None

    # -- presenting ---------------------------------------------------------------------------------
    def summary(self, design: Design) -> str:
        """The table ``synth`` prints."""

    def verify_summary(self, result: VerificationResult) -> str:
        """The table ``verify`` prints."""

    def report_sections(self, spec, design: Design, ctx: dict) -> list:
        """The method's report sections (:class:`servosynth.blocks.Section`) after the spec.

        ``ctx`` carries ``quick`` and collects what :meth:`paper_rows` reuses.
        """

    def paper_rows(self, spec, design: Design, ctx: dict) -> list:
        """Rows of the report's paper-versus-servosynth table (:class:`servosynth.blocks.PaperRow`)."""
        return []
