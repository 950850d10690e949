"""Registry of design methods: each module gives a pydantic ``MethodSpec`` and the CLI actions.

A method module defines

- ``MethodSpec``: a StrictModel with ``kind: Literal["..."]`` and the method's weights;
- ``PLANTS``: the plant-spec ``model`` names it accepts;
- ``synth(spec) -> dict``: the ``synth --out`` JSON (common fields: method, gains, cost,
  spectral_radius, status, requirements) and raises DesignFailure when no design results;
- ``summary(result) -> str``: the table printed by ``synth``;
- optionally ``verify(spec, gains_json) -> dict`` with a top-level ``"passed": bool``,
  ``verify_summary(result) -> str``, and further actions listed in ``ACTIONS``.
"""

from __future__ import annotations

import importlib

# kind -> module; adding a method is one line here.
_MODULES = {
    "delayed_output_lq": "servosynth.methods.delayed_output",
    "robust_deterministic": "servosynth.methods.robust_deterministic",
    "pid_pdf": "servosynth.methods.pid_pdf",
}


def modules():
    return {kind: importlib.import_module(name) for kind, name in _MODULES.items()}


def module_for(kind: str):
    return importlib.import_module(_MODULES[kind])
