"""Packaging: the model folders are the package's own subpackages, and what is installed is what is tested."""

from __future__ import annotations

import hashlib
import os
from importlib import metadata
from pathlib import Path

import servosynth

ROOT = Path(__file__).resolve().parents[2]
MODEL_FOLDERS = ("plants", "synthesis", "verification")


def test_model_folders_are_linked_into_the_package():
    # a symlink, not a copy: one file per module, seen the same by the interpreter, ruff and import-linter
    for name in MODEL_FOLDERS:
        link = ROOT / "servosynth" / name
        assert link.is_symlink(), f"servosynth/{name} is not a link to ../{name}"
        assert os.readlink(link) == f"../{name}"
        assert (link / "__init__.py").resolve() == (ROOT / name / "__init__.py").resolve()


def test_model_subpackages_come_from_the_same_tree_as_the_package():
    import servosynth.plants
    import servosynth.synthesis
    import servosynth.verification

    base = Path(servosynth.__file__).resolve().parent.parent
    for mod in (servosynth.plants, servosynth.synthesis, servosynth.verification):
        assert Path(mod.__file__).resolve().is_relative_to(base), (mod.__name__, mod.__file__)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_installed_files_equal_the_checkout():
    """A wheel install holds every module of the checkout, byte for byte (an editable one is the checkout)."""
    # the installed wheel's record, not a build's servosynth.egg-info left in the checkout
    (dist,) = [d for d in metadata.distributions(name="servosynth") if d.read_text("RECORD") is not None]
    installed = {
        str(f): f for f in dist.files or () if str(f).startswith("servosynth/") and str(f).endswith(".py")
    }
    checkout = {}
    for folder, dirs, files in os.walk(ROOT / "servosynth", followlinks=True):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files:
            if f.endswith(".py"):
                checkout[(Path(folder) / f).relative_to(ROOT).as_posix()] = Path(folder) / f
    here = Path(servosynth.__file__).resolve().parent
    if not installed:  # editable: the checkout is imported directly
        assert here == (ROOT / "servosynth").resolve()
        return
    missing = sorted(set(checkout) - set(installed))
    assert not missing, f"not installed: {missing}"
    extra = sorted(set(installed) - set(checkout))
    assert not extra, f"installed but not in the checkout: {extra}"
    changed = [k for k, f in installed.items() if _digest(Path(dist.locate_file(f))) != _digest(checkout[k])]
    assert not changed, f"installed copy differs from the checkout (reinstall): {changed}"
