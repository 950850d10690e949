"""Registry of design methods: ``method.kind`` -> one :class:`~servosynth.methods.base.Method` object.

Adding a method is one package ``methods/<kind>/`` (``spec.py``: its spec sections, ``method.py``: the
``Method`` subclass, ``report.py``: its report sections) and one line in ``_BUNDLED`` (or a call to
:func:`register` from your own code). Every bundled method is imported with this package, so a method
that lacks a part fails here, naming the part.
"""

from __future__ import annotations

import importlib

from servosynth.methods.base import METRICS, Command, Method, SynthOption

__all__ = ["METRICS", "Command", "Method", "SynthOption", "get", "methods", "register"]

_BUNDLED = (
    "servosynth.methods.delayed_output_lq.method:DelayedOutputLQ",
    "servosynth.methods.robust_deterministic.method:RobustDeterministic",
    "servosynth.methods.pid_pdf.method:PidPdf",
)
_REGISTRY: dict[str, Method] = {}


def register(cls: type[Method]) -> type[Method]:
    """Make a method class usable from specs (``method.kind``); usable as a class decorator."""
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"{cls!r} is not a Method subclass")
    _REGISTRY[cls.kind] = cls()
    from servosynth import spec  # the spec model is assembled from the registries

    spec.registry_changed()
    return cls


def methods() -> dict[str, Method]:
    return dict(_REGISTRY)


def get(kind: str) -> Method:
    try:
        return _REGISTRY[kind]
    except KeyError:
        raise ValueError(f"unknown method {kind!r}; known: {', '.join(sorted(_REGISTRY))}") from None


for _path in _BUNDLED:
    _mod, _, _name = _path.partition(":")
    _cls = getattr(importlib.import_module(_mod), _name)
    _REGISTRY[_cls.kind] = _cls()
