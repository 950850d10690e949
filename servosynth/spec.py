"""The YAML design spec: one pydantic model assembled from the registered plants and methods."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Union

import numpy as np
import yaml
from pydantic import Field, SkipValidation, ValidationError, create_model, model_validator

from servosynth.errors import InputError
from servosynth.spec_base import (
    MATRIX_TAG,
    VECTOR_TAG,
    Requirements,
    StrictModel,
    VerificationSpec,
    key_path,
    verification_section,
)


class _SpecBase(StrictModel):
    name: str | None = Field(None, description="label used in reports")
    description: str | None = None
    sample_time: float | None = Field(None, gt=0, description="controller sample time T, s")
    requirements: Requirements = Field(default_factory=Requirements)
    verification: VerificationSpec = Field(default_factory=VerificationSpec)
    paper: Any = Field(
        None,
        description="reference values printed in the paper, compared side by side in reports "
        "(its fields are the method's Paper model)",
    )

    @model_validator(mode="after")
    def _whole_spec(self):
        from servosynth import methods

        method = methods.get(self.method.kind)
        why = method.accepts(self.plant)
        if why is not None:
            raise ValueError(
                f"plant.model: method {method.kind!r} cannot design for {self.plant.model!r}: {why}"
            )
        unused = [k for k, v in self.requirements if v is not None and k not in method.requirements]
        if unused:
            raise ValueError(
                f"requirements.{unused[0]}: method {method.kind!r} does not evaluate it "
                f"(it evaluates: {', '.join(sorted(method.requirements)) or 'none'})"
            )
        if self.paper is not None:
            if method.Paper is None:
                raise ValueError(f"paper: method {method.kind!r} has no paper values to compare")
            try:
                paper = method.Paper.model_validate(self.paper)
            except ValidationError as exc:
                where, msg = validation_message(exc)
                raise ValueError(f"{_join('paper', '' if where == 'spec' else where)}: {msg}") from None
            object.__setattr__(self, "paper", paper)  # validated once; frozen afterwards
        v = self.verification
        if v.pwm_coast:
            from servosynth.plants.linear import LinearPlant
            from servosynth.verification.sampled import pwm_coast_state

            plant = self.plant.build()
            if isinstance(plant, LinearPlant):
                try:
                    pwm_coast_state(plant)
                except ValueError as exc:
                    raise ValueError(f"verification.pwm_coast: {exc}") from None
        method.check(self)
        return self


def _paper_description() -> str:
    from servosynth import methods

    which = [f"{m.Paper.__name__} for {k}" for k, m in methods.methods().items() if m.Paper is not None]
    return f"{_SpecBase.model_fields['paper'].description}: {', '.join(which)}"


_TAGS: set[str] = set()
_MODEL = None


def registry_changed() -> None:
    """Forget the assembled spec model (a plant or a method was registered)."""
    global _MODEL
    _MODEL = None


def spec_model():
    """The pydantic model of a whole spec, assembled from the registered plants and methods."""
    global _MODEL
    if _MODEL is None:
        from servosynth import methods
        from servosynth.plant_specs import model_name, plant_specs

        plants = list(plant_specs().values())
        method_specs = [m.Spec for m in methods.methods().values()]
        _TAGS.clear()
        _TAGS.update(model_name(c) for c in plants)
        _TAGS.update(methods.methods())

        def union(classes, key):
            if len(classes) == 1:
                return classes[0]
            return Annotated[Union[tuple(classes)], Field(discriminator=key)]  # noqa: UP007

        papers = tuple(dict.fromkeys(m.Paper for m in methods.methods().values() if m.Paper is not None))
        # the schema shows every method's Paper; the whole-spec check validates against the method's own
        paper_type = SkipValidation[Union[papers + (type(None),)]] if papers else Any  # noqa: UP007
        section = verification_section()  # with the fields of any chain stage registered at run time
        _MODEL = create_model(
            "Spec",
            __base__=_SpecBase,
            plant=(union(plants, "model"), Field(description="plant model and its parameters")),
            method=(union(method_specs, "kind"), Field(description="design method and its weights")),
            paper=(paper_type, Field(None, description=_paper_description())),
            verification=(section, Field(default_factory=section)),
        )
    return _MODEL


def _format_loc(loc) -> str:
    where = ""
    for p in loc:
        if where and (p in _TAGS or p in (VECTOR_TAG, MATRIX_TAG)):
            continue  # union branch tags pydantic inserts into locations: not fields
        where = key_path(where, p)
    return where


# a validator's message that starts with a field ("A: ...", "method.Q: ...", "friction[0].column: ...")
_KEY = r"""\[(?:\d+|'(?:[^'\\\n]|\\.)*'|"(?:[^"\\\n]|\\.)*")\]"""  # [3], ['a key'], ["it's"]
_FIELD_PREFIX = re.compile(rf"^((?:[A-Za-z_]\w*|{_KEY})(?:\.[A-Za-z_]\w*|{_KEY})*): (.+)$", re.S)


def _join(where: str, field: str) -> str:
    if not field:
        return where
    return f"{where}{'' if field.startswith('[') or not where else '.'}{field}"


def validation_message(exc: ValidationError) -> tuple[str, str]:
    """(dotted field path, problem) of the first error of ``exc``, worded for a spec's author."""
    errors = exc.errors()
    err = errors[0]
    where = _format_loc(err["loc"])
    msg = err["msg"]
    kind = err["type"]
    if kind == "value_error":
        msg = msg.removeprefix("Value error, ")
        m = _FIELD_PREFIX.match(msg)
        if m:  # a model's own check names a field relative to the model
            where, msg = _join(where, m.group(1)), m.group(2)
    elif kind == "extra_forbidden":
        msg = "unknown key"
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        ctx = err.get("ctx", {})
        key = ctx.get("discriminator", "").strip("'")
        where = _join(where, key) if key else where
        if kind == "union_tag_not_found":
            msg = "required key missing"
        else:
            known = ctx.get("expected_tags", "").replace("'", "")
            msg = f"unknown {key or 'kind'} {_shown(ctx.get('tag'))}; known: {known}"
    elif kind == "missing":
        msg = "required key missing"
    elif kind == "finite_number":
        msg = f"must be a finite number, got {_shown(err.get('input'))}"
    elif kind in ("float_parsing", "int_parsing", "float_type", "int_type"):
        msg = f"must be a number, got {_shown(err.get('input'))}"
    elif kind in ("too_short", "too_long"):
        ctx = err.get("ctx", {})
        short = kind == "too_short"
        bound = f"at least {ctx.get('min_length')}" if short else f"at most {ctx.get('max_length')}"
        msg = f"must have {bound} entries, got {ctx.get('actual_length')}"
    elif kind in _TYPE_WORDS:
        msg = f"must be {_TYPE_WORDS[kind]}, got {_shown(err.get('input'))}"
    elif msg.startswith("Input should be "):
        msg = f"must be {msg.removeprefix('Input should be ')}, got {_shown(err.get('input'))}"
    extra = len(errors) - 1
    if extra:
        msg += f" (and {extra} more problem{'s' if extra > 1 else ''})"
    return where or "spec", " ".join(msg.split())


_TYPE_WORDS = {
    "dict_type": "a mapping",
    "model_type": "a mapping of fields",
    "model_attributes_type": "a mapping of fields",
    "list_type": "a list",
    "tuple_type": "a list",
    "string_type": "text",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
}


def _shown(value) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list | tuple):
        return "a list"
    text = repr(value) if isinstance(value, str) else str(value)
    return text if len(text) <= 40 else text[:37] + "..."


def parse_spec(data: Any, source: str = "spec"):
    """Validate a spec given as a mapping; raises InputError naming the field."""
    if not isinstance(data, dict):
        raise InputError(source, "expected a mapping of spec fields at the top level")
    try:
        return spec_model().model_validate(data)
    except ValidationError as exc:
        where, msg = validation_message(exc)
        raise InputError(f"{source}: {where}", msg) from None


MAX_SPEC_BYTES = 1 << 20
"""Largest spec file read (a spec with a 60-state plant is about 50 kB)."""
MAX_DEPTH = 64
"""Deepest nesting of mappings and lists in a spec file."""
MAX_NODES = 200_000
"""Most values a spec may hold once YAML aliases are expanded (what validation walks)."""


class _Refused(Exception):
    def __init__(self, problem: str, mark=None):
        super().__init__(problem)
        self.problem = f"{problem}{f' (line {mark.line + 1})' if mark is not None else ''}"


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with a nesting bound and duplicate keys refused."""

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Refused(f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: PyYAML's own error names it
                continue
            if duplicate:
                raise _Refused(f"key {key!r} appears twice in one mapping", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def _count_nodes(data) -> int:
    """Values in ``data`` counting every alias use (stops once above :data:`MAX_NODES`)."""
    count, stack = 0, [data]
    while stack and count <= MAX_NODES:
        node = stack.pop()
        count += 1
        if isinstance(node, dict):
            stack.extend(node.keys())
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return count


def load_yaml(text: str, source: str = "spec"):
    """A YAML document as Python data, bounded in nesting and size; InputError naming ``source``."""
    if len(text) > MAX_SPEC_BYTES:
        raise InputError(source, f"is {len(text)} characters; a spec is at most {MAX_SPEC_BYTES} (1 MiB)")
    try:
        data = yaml.load(text, Loader=_BoundedLoader)  # noqa: S506 (a SafeLoader subclass)
    except _Refused as exc:
        raise InputError(source, exc.problem) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(source, f"YAML syntax error{line}: {problem}") from None
    except RecursionError:  # a bound above is missing a case: still bad input, not a crash
        raise InputError(source, "nested too deeply") from None
    if _count_nodes(data) > MAX_NODES:
        raise InputError(source, f"holds more than {MAX_NODES} values once its aliases are expanded")
    return data


def load_spec(path: str | Path):
    """Read and validate a YAML spec file; raises InputError with a one-line reason."""
    path = Path(path)
    if not path.exists():
        raise InputError(str(path), "file not found")
    if not path.is_file():
        raise InputError(str(path), "not a file")
    try:
        if path.stat().st_size > 4 * MAX_SPEC_BYTES:  # refuse before reading a huge file whole
            raise InputError(str(path), f"is {path.stat().st_size} bytes; a spec is at most 1 MiB")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(path), f"cannot read: {exc}") from None
    data = load_yaml(text, str(path))
    if data is None:
        raise InputError(str(path), "empty spec")
    return parse_spec(data, str(path))


def spec_warnings(spec) -> list[str]:
    """Doubts about a valid spec, one line each: the sample time against the plant's modes, and what a
    PWM bridge's coast does and does not reach.

    A lightly damped mode above the Nyquist frequency π/T aliases in the sampled loop, and an unstable
    mode growing by more than e per sample is out of reach of a controller at that rate. Well-damped
    fast real poles are sampled exactly by the ZOH and do not warn.
    """
    from servosynth.plants.linear import LinearPlant

    T = spec.sample_time
    if T is None:
        return []
    plant = spec.plant.build()
    if not isinstance(plant, LinearPlant):
        return []
    out = []
    v = spec.verification
    if v.pwm_coast:
        out.append(
            "verification.pwm_coast: only the simulation has the bridge's coast; the linear design and the "
            "describing-function prediction take the current as continuous"
        )
    elif v.pwm_supply is not None:
        from servosynth.verification.sampled import pwm_coast_state

        try:
            pwm_coast_state(plant)
        except ValueError as exc:
            out.append(f"verification.pwm_supply: diagnose will not try the bridge's coast, which {exc}")
    lam = np.linalg.eigvals(plant.A)
    osc = [z for z in lam if z.imag > 0 and abs(z.imag) * T >= np.pi]
    if osc:
        z = max(osc, key=lambda z: z.imag)
        out.append(
            f"sample_time: the plant's mode {z.real:.4g} ± {z.imag:.4g}j rad/s lies above the Nyquist "
            f"frequency π/T = {np.pi / T:.4g} rad/s and aliases in the sampled loop (a shorter sample_time?)"
        )
    fast = [z for z in lam if z.real * T > 1.0]
    if fast:
        z = max(fast, key=lambda z: z.real)
        out.append(
            f"sample_time: the plant's unstable mode at {z.real:.4g} 1/s grows by e^(λT) = "
            f"{np.exp(z.real * T):.3g} per sample (a shorter sample_time?)"
        )
    return out


def schema() -> dict:
    return spec_model().model_json_schema()
