"""Every fault of tests/mutation/mutation_check.py still names code that exists, exactly once.

The check itself is slow and not collected; a refactor that moves a mutated line makes its
mutant STALE and the kill rate silently shrinks. This keeps the list in step with the code.
"""

from __future__ import annotations

import runpy

import pytest

from tests.support import ROOT

MUTANTS = runpy.run_path(str(ROOT / "tests" / "mutation" / "mutation_check.py"))["MUTANTS"]


@pytest.mark.parametrize("m", MUTANTS, ids=lambda m: m.name)
def test_the_mutated_text_occurs_once(m):
    assert (ROOT / m.path).read_text().count(m.old) == 1, f"{m.name}: {m.old!r} in {m.path}"
