"""Test helpers: the bundled examples, and comparing a computed value with a printed one (a paper's
table, our notes) at the printed precision.

A printed number carries its precision in its digits: "0.0392" means 0.0392 ± 0.00005, "288" means
288 ± 0.5, "2400" means 2400 ± 50 (trailing zeros of an integer are not significant), "2.3e-4" means
(2.3 ± 0.05)e-4. Values read from YAML keep their digits in ``repr`` (33.3, 127.6) except an integer
written with trailing zeros, which the rule above covers.
"""

from __future__ import annotations

import re
import subprocess
import sys
from decimal import Decimal
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
LINEAR_EXAMPLES = ("dc_motor_servo", "two_mass_drive")
BUNDLED_EXAMPLES = ("kim_flexible_joint", "kang_scara", "nikolic_rzryry")


def example(name: str) -> dict:
    """The bundled spec ``examples/<name>.yaml`` (the papers' numbers live in its ``paper:`` key)."""
    return yaml.safe_load((EXAMPLES / f"{name}.yaml").read_text())


_NUMBER = re.compile(r"^[+−-]?\d+(\.\d*)?([eE][+−-]?\d+)?$")


def unit(printed) -> float:
    """One unit in the last printed digit of ``printed`` (a string or a number from YAML)."""
    text = printed if isinstance(printed, str) else repr(printed)
    text = text.strip().replace("−", "-").replace("\u2009", "")
    if not _NUMBER.match(text):
        raise ValueError(f"not a printed number: {printed!r}")
    d = Decimal(text)
    exp = d.as_tuple().exponent
    if exp >= 0 and "." not in text and "e" not in text.lower():  # an integer: 2400 -> unit 100
        digits = text.lstrip("+-")
        exp = len(digits) - len(digits.rstrip("0")) if digits.strip("0") else 0
    return float(Decimal(1).scaleb(exp))


def value(printed) -> float:
    text = printed if isinstance(printed, str) else repr(printed)
    return float(text.strip().replace("−", "-").replace("\u2009", ""))


def units_off(computed: float, printed) -> float:
    """``|computed − printed|`` in units of the printed last digit (≤ 0.5: the printed value is the
    computed one rounded)."""
    return abs(float(computed) - value(printed)) / unit(printed)


def rounds_to(computed: float, printed, slack: float = 1e-6) -> bool:
    """``computed`` rounds to ``printed`` at the printed precision (``slack`` units for a computed
    value sitting on a rounding boundary)."""
    return units_off(computed, printed) <= 0.5 + slack


def example_data(name: str) -> dict:
    """A fresh mapping of ``examples/<name>.yaml`` (yours to change)."""
    return example(name)


def run_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """``python -m servosynth ARGS`` in a fresh interpreter (the real interface, exit code and all)."""
    return subprocess.run(
        [sys.executable, "-m", "servosynth", *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


def light_example(name: str) -> dict:
    """A bundled example with the lighter knobs the command-line tests use (same method, same plant):
    Kang without the μ* bisection and with two θ2 points; Nikolić without the NLP cross-check and the
    coupled K_I sweeps (single-joint K_I); Kim as it is."""
    data = example_data(name)
    m = data["method"]
    if name == "kang_scara":
        m["theta2_grid"] = 2
        m["mu_star_simulation"] = None
    elif name == "nikolic_rzryry":
        m.update(nlp_cross_check=False, coupled_K_I=False, coupled_schedule_steps=None)
    return data
