"""Every registered plant and method, as diffrax's tests run every solver: what each declares holds.

Parametrised over the registries, so a plant or method added later is held to the same checks without a
new test: its parameters rebuild the same plant, its sweep factors' grids are valid points, a bundled
example names it, and its typed paper section reads the example's paper values.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from servosynth import methods, plant_specs
from servosynth.spec import parse_spec
from servosynth.sweep import apply_point, factors_of
from tests.support import BUNDLED_EXAMPLES, LINEAR_EXAMPLES, example_data

EXAMPLES = BUNDLED_EXAMPLES + LINEAR_EXAMPLES + ("kim_robust",)
SPECS = {name: parse_spec(example_data(name), name) for name in EXAMPLES}


@pytest.mark.parametrize("model", sorted(plant_specs.plant_specs()))
def test_every_plant_has_an_example(model):
    assert any(s.plant.model == model for s in SPECS.values()), f"no bundled example uses plant {model!r}"


@pytest.mark.parametrize("kind", sorted(methods.methods()))
def test_every_method_has_an_example_and_reads_its_paper(kind):
    uses = [s for s in SPECS.values() if s.method.kind == kind]
    assert uses, f"no bundled example uses method {kind!r}"
    method = methods.get(kind)
    for s in uses:
        assert method.accepts(s.plant) is None
        names = method.gain_names(s)
        assert len(names) == len(set(names)) > 0
        if s.paper is not None:
            assert isinstance(s.paper, method.Paper)


@pytest.mark.parametrize("name", EXAMPLES)
def test_parameters_rebuild_the_same_plant(name):
    plant = SPECS[name].plant
    params = plant.parameters()
    assert len({p.name for p in params}) == len(params)
    for p in params:
        lo, hi = p.bounds
        assert lo <= p.value <= hi, p
    same = plant.with_parameters(**{p.name: p.value for p in params})
    a, b = plant.build(), same.build()
    for attr in ("A", "B", "C"):
        if hasattr(a, attr):
            assert np.allclose(getattr(a, attr), getattr(b, attr), rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match="unknown parameter"):
        plant.with_parameters(no_such_parameter=1.0)


@pytest.mark.parametrize("name", EXAMPLES)
def test_every_factor_grid_point_is_a_valid_spec(name):
    spec = SPECS[name]
    factors = factors_of(spec)
    assert factors, f"{name}: no sweep factors"
    for f in factors.values():
        for v in f.grid:
            f.check(v)
            data, _ = apply_point(copy.deepcopy(example_data(name)), {f.name: v})
            parse_spec(data, f"{name} with {f.name}={v}")
    for fname in type(spec.plant).report_factors:
        if fname in factors:
            assert len(factors[fname].grid) >= 2


def test_scale_factors_scale_what_they_say():
    data = example_data("two_mass_drive")
    d, _ = apply_point(data, {"load_inertia_scale": 2.0, "friction_scale": 0.5})
    A0, A1 = np.array(data["plant"]["A"]), np.array(d["plant"]["A"])
    assert np.allclose(A1[1], A0[1] / 2) and np.allclose(A1[3], A0[3])  # the load row only
    assert [f["level"] for f in d["plant"]["friction"]] == [0.025, 0.01]
