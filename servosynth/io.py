"""File helpers: atomic writes that never clobber an input, and JSON loading with clear errors."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from servosynth.errors import InputError


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _finite(obj):
    """JSON has no inf/nan: unbounded ends become null, as the contracts specify."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, np.generic):
        return _finite(obj.item())
    return obj


def check_output_path(out: str | Path, inputs: list[str | Path]) -> Path:
    """Refuse an output path that is one of the inputs (a spec is never overwritten)."""
    out = Path(out)
    for p in inputs:
        if p is not None and Path(p).exists() and out.exists() and out.samefile(p):
            raise InputError(str(out), "output would overwrite an input file; choose another --out")
        if p is not None and out.resolve() == Path(p).resolve():
            raise InputError(str(out), "output would overwrite an input file; choose another --out")
    if out.exists() and out.is_dir():
        raise InputError(str(out), "is a directory, expected a file path")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise InputError(str(out), f"directory {parent} does not exist")
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Write whole or not at all: a temp file in the same directory, then an atomic rename."""
    path = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    try:
        fd, tmp = tempfile.mkstemp(dir=path.resolve().parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:  # a full disk or a read-only directory is the output path's problem, not a bug
        raise InputError(str(path), f"cannot write: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; an output is as open() would make it
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(str(path), f"cannot write: {exc.strerror or exc}") from None
        raise


def dumps_json(obj) -> str:
    return json.dumps(_finite(json.loads(json.dumps(obj, default=_default))), indent=2) + "\n"


def write_json(path: str | Path, obj) -> None:
    write_atomic(path, dumps_json(obj))


MAX_JSON_BYTES = 64 << 20
"""Largest JSON input read (a synth result is a few kB; a sweep-sized one a few MB)."""


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(k)
        out[k] = v
    return out


class _Duplicate(Exception):
    pass


def load_json(path: str | Path) -> dict:
    """A JSON object from a file; InputError naming the file for anything else."""
    path = Path(path)
    if not path.exists():
        raise InputError(str(path), "file not found")
    if not path.is_file():
        raise InputError(str(path), "not a file")
    try:
        if path.stat().st_size > MAX_JSON_BYTES:
            raise InputError(str(path), f"is {path.stat().st_size} bytes; at most {MAX_JSON_BYTES} are read")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(path), f"cannot read: {exc}") from None
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise InputError(str(path), f"invalid JSON at line {exc.lineno}: {exc.msg}") from None
    except _Duplicate as exc:
        raise InputError(str(path), f"key {exc.args[0]!r} appears twice in one object") from None
    except RecursionError:
        raise InputError(str(path), "nested too deeply") from None
    except ValueError as exc:  # e.g. an integer literal with more digits than Python converts
        raise InputError(str(path), f"invalid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(str(path), "expected a JSON object")
    return data


def load_spec_file(path: str | Path, warn=True):
    """The validated spec of a YAML file, or InputError naming the file and field.

    With ``warn``, doubts about a valid spec (:func:`servosynth.spec.spec_warnings`) go to stderr,
    one line each.
    """
    import sys

    from servosynth.spec import load_spec, spec_warnings

    spec = load_spec(path)
    if warn:
        for w in spec_warnings(spec):
            print(f"servosynth: warning: {path}: {w}", file=sys.stderr)
    return spec


def spec_digest(path: str | Path) -> str | None:
    """SHA-256 of a spec file's bytes (stamped into results; None when it cannot be read)."""
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def load_design(path: str | Path, spec, spec_path: str | Path | None = None):
    """The design or gains a file holds, checked against ``spec``: a :class:`~servosynth.design.Design`
    for the JSON ``synth`` writes, a :class:`~servosynth.design.Gains` for a hand-written
    ``{"gains": {...}}``.

    Every gain must be a finite number and the names exactly the gains of the controller (an extra,
    foreign or missing gain is named). A file that states a ``structure`` (``synth`` writes it) must
    state the spec's: a gains file for another sample time, say, is refused naming the field. A file
    without one takes the spec's structure. With ``spec_path``, a file that ``synth`` wrote for another
    spec (or for this one before it was edited) is used, with a warning on stderr.
    """
    from pydantic import ValidationError

    from servosynth import methods
    from servosynth.design import Gains
    from servosynth.spec import validation_message
    from servosynth.spec_base import key_path

    data = load_json(path)
    gains = data.get("gains")
    if not isinstance(gains, dict):
        raise InputError(str(path), 'expected a "gains" object (the JSON that synth writes)')
    if not gains:
        raise InputError(f"{path}: gains", "is empty")
    for k, v in gains.items():
        if not isinstance(v, int | float) or isinstance(v, bool):
            shown = "null" if v is None else json.dumps(v)[:40]
            raise InputError(f"{path}: {key_path('gains', k)}", f"must be a number, got {shown}")
        try:
            finite = math.isfinite(float(v))
        except OverflowError:  # an integer beyond float range
            finite = False
        if not finite:
            raise InputError(f"{path}: {key_path('gains', k)}", f"must be finite, got {str(v)[:40]}")
    method = methods.get(spec.method.kind)
    structure = method.structure(spec)
    if "structure" in data and data.get("method") != spec.method.kind:
        shown = repr(data.get("method"))[:40]
        raise InputError(str(path), f"method: {shown}, but the spec's method is {spec.method.kind!r}")
    if data.get("structure") is not None:
        try:
            stated = type(structure).model_validate(data["structure"])
        except ValidationError as exc:
            where, msg = validation_message(exc)
            field = "structure" if where == "spec" else f"structure.{where}"
            raise InputError(f"{path}: {field}", msg) from None
        wrong = stated.mismatch(structure)
        if wrong is not None:
            raise InputError(str(path), wrong)
    names = structure.gain_names
    extra = [k for k in gains if k not in names]
    missing = [k for k in names if k not in gains]
    if extra:
        raise InputError(
            f"{path}: {key_path('gains', extra[0])}",
            f"not a gain of this spec's controller (its gains: {', '.join(names)})",
        )
    if missing:
        raise InputError(f"{path}: gains", f"missing {', '.join(missing)} for this spec's controller")
    digest = data.get("spec_sha256")
    if spec_path is not None and isinstance(digest, str) and digest != spec_digest(spec_path):
        import sys

        made_for = data.get("spec", "another spec")
        print(
            f"servosynth: warning: {path} was written by synth for {made_for}, not for {spec_path} "
            "as it is now; its gains are used as they are",
            file=sys.stderr,
        )
    ordered = {k: float(gains[k]) for k in names}
    if data.get("method") == spec.method.kind and "status" in data:
        try:
            return method.Design.from_json({**data, "gains": ordered, "structure": structure})
        except ValidationError as exc:
            where, msg = validation_message(exc)
            raise InputError(f"{path}: {where}", msg) from None
    return Gains(spec.method.kind, structure, ordered)
