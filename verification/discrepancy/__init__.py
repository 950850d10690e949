"""Model-discrepancy workflow: where simulation and measurement disagree, which effects are missing, how big.

Public API: :func:`load_csv` / :func:`from_arrays` (run data), :func:`check_record`,
:func:`diagnose` -> :class:`Diagnosis`, :class:`Model` (plant + loop options of a spec),
:func:`model_from_spec`, and the effect library :mod:`servosynth.verification.discrepancy.effects`.
"""

from servosynth.verification.discrepancy.data import DataError, RunData, check_record, from_arrays, load_csv
from servosynth.verification.discrepancy.model import Model, closed_replay, plant_replay
from servosynth.verification.discrepancy.result import Diagnosis
from servosynth.verification.discrepancy.workflow import diagnose, model_from_spec

__all__ = [
    "DataError",
    "Diagnosis",
    "Model",
    "RunData",
    "check_record",
    "closed_replay",
    "diagnose",
    "from_arrays",
    "load_csv",
    "model_from_spec",
    "plant_replay",
]
