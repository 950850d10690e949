"""The YAML design spec: one pydantic model assembled from the registered plants and methods."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Union

import yaml
from pydantic import Field, ValidationError, create_model, model_validator

from servosynth import methods as _methods
from servosynth.errors import InputError
from servosynth.plant_specs import PLANT_SPECS
from servosynth.spec_base import Requirements, StrictModel, VerificationSpec


class _SpecBase(StrictModel):
    name: str | None = Field(None, description="label used in reports")
    description: str | None = None
    sample_time: float | None = Field(None, gt=0, description="controller sample time T, s")
    requirements: Requirements = Field(default_factory=Requirements)
    verification: VerificationSpec = Field(default_factory=VerificationSpec)
    paper: dict[str, Any] | None = Field(
        None, description="reference values printed in the paper, compared side by side in reports"
    )

    @model_validator(mode="after")
    def _plant_fits_method(self):
        mod = _methods.module_for(self.method.kind)
        if self.plant.model not in mod.PLANTS:
            raise ValueError(
                f"method {self.method.kind!r} works with plant models {', '.join(mod.PLANTS)}, "
                f"not {self.plant.model!r}"
            )
        check = getattr(mod, "check_spec", None)
        if check is not None:
            check(self)
        return self


def _build_spec_model():
    mods = list(_methods.modules().values())
    plants = list(PLANT_SPECS) + [m.PLANT_SPEC for m in mods if hasattr(m, "PLANT_SPEC")]
    method_specs = [m.MethodSpec for m in mods]

    def union(classes, key):
        if len(classes) == 1:
            return classes[0]
        return Annotated[Union[tuple(classes)], Field(discriminator=key)]  # noqa: UP007

    return create_model(
        "Spec",
        __base__=_SpecBase,
        plant=(union(plants, "model"), Field(description="plant model and its parameters")),
        method=(union(method_specs, "kind"), Field(description="design method and its weights")),
    )


Spec = _build_spec_model()


def _format_loc(loc) -> str:
    parts = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        elif parts and p in _TAGS:  # discriminator tags pydantic inserts into union locations
            continue
        else:
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "spec"


_TAGS = set()


def _collect_tags():
    for m in _methods.modules().values():
        _TAGS.add(m.MethodSpec.model_fields["kind"].annotation.__args__[0])
        if hasattr(m, "PLANT_SPEC"):
            _TAGS.add(m.PLANT_SPEC.model_fields["model"].annotation.__args__[0])
    for c in PLANT_SPECS:
        _TAGS.add(c.model_fields["model"].annotation.__args__[0])


_collect_tags()


def validation_message(exc: ValidationError) -> tuple[str, str]:
    err = exc.errors()[0]
    where = _format_loc(err["loc"])
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "union_tag_invalid":
        msg = msg.replace("Input tag", "value").replace("found using", "for")
    extra = len(exc.errors()) - 1
    if extra:
        msg += f" (and {extra} more problem{'s' if extra > 1 else ''})"
    return where, msg


def parse_spec(data: Any, source: str = "spec"):
    """Validate a spec given as a mapping; raises InputError naming the field."""
    if not isinstance(data, dict):
        raise InputError(source, "expected a mapping of spec fields at the top level")
    try:
        return Spec.model_validate(data)
    except ValidationError as exc:
        where, msg = validation_message(exc)
        raise InputError(f"{source}: {where}", msg) from None


def load_spec(path: str | Path):
    """Read and validate a YAML spec file; raises InputError with a one-line reason."""
    path = Path(path)
    if not path.exists():
        raise InputError(str(path), "file not found")
    if not path.is_file():
        raise InputError(str(path), "not a file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(path), f"cannot read: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(str(path), f"YAML syntax error{line}: {problem}") from None
    if data is None:
        raise InputError(str(path), "empty spec")
    return parse_spec(data, str(path))


def schema() -> dict:
    return Spec.model_json_schema()
