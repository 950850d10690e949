"""Importing the synthesis layer loads CasADi only with the module that builds IPOPT solvers.

``check`` and ``schema`` import the methods, which import the design problems; CasADi is loaded
when a problem is solved, through :mod:`servosynth.synthesis.ipopt`. Each check runs in a fresh
interpreter, where nothing else has imported CasADi yet.
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import servosynth.synthesis

SOLVER_MODULES = {"servosynth.synthesis.ipopt"}
"""The modules that build solvers, and so import CasADi on import."""

_WHO_LOADS_CASADI = """
import importlib, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
    if "casadi" in sys.modules:
        print(name)
        break
"""


def synthesis_modules() -> list[str]:
    prefix = servosynth.synthesis.__name__ + "."
    return sorted(m.name for m in pkgutil.walk_packages(servosynth.synthesis.__path__, prefix))


def first_to_load_casadi(names) -> str:
    out = subprocess.run(
        [sys.executable, "-c", _WHO_LOADS_CASADI, *names], capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_no_synthesis_module_but_the_solver_bridge_imports_casadi():
    names = [n for n in synthesis_modules() if n not in SOLVER_MODULES]
    assert (
        "servosynth.synthesis.lq_problem" in names
        and "servosynth.synthesis.plant_set_design.problem" in names
    )
    assert first_to_load_casadi(names) == ""


def test_the_solver_bridge_does_import_casadi():
    # the check above would pass vacuously if the probe could not see CasADi being imported
    assert first_to_load_casadi(sorted(SOLVER_MODULES)) == "servosynth.synthesis.ipopt"
