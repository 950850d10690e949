"""The plants one delayed-output design must serve, with labels and the parameters that tell them apart."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from servosynth.plants.linear import LinearPlant, as_plant


@dataclass(frozen=True)
class PlantSet:
    """Plants a design must serve, with labels and the parameters that tell them apart.

    Build with :meth:`from_range` (a physical parameter of a bundled plant, e.g. Kim's load
    inertia ``J``), :meth:`from_values` or :meth:`from_variants` (A, B, C variants of a linear
    plant). ``nominal`` indexes the plant the single-plant design and the simulations use.
    """

    plants: tuple[LinearPlant, ...]
    labels: tuple[str, ...]
    parameters: tuple[dict, ...]
    nominal: int = 0

    def __post_init__(self):
        object.__setattr__(self, "plants", tuple(as_plant(p) for p in self.plants))
        n = len(self.plants)
        if n == 0:
            raise ValueError("a plant set needs at least one plant")
        if len(self.labels) != n or len(self.parameters) != n:
            raise ValueError("plants, labels and parameters must have the same length")
        if len(set(self.labels)) != n:
            raise ValueError(f"plant labels must be distinct: {self.labels}")
        if not 0 <= self.nominal < n:
            raise ValueError(f"nominal index {self.nominal} outside 0..{n - 1}")
        sizes = {(p.n_states, p.B.shape[1], p.C.shape[0]) for p in self.plants}
        if len(sizes) != 1:
            raise ValueError(f"plants of a set must have the same state, input and output sizes: {sizes}")

    def __len__(self):
        return len(self.plants)

    @classmethod
    def from_values(
        cls,
        build: Callable[..., LinearPlant],
        name: str,
        values: Sequence[float],
        *,
        nominal_value: float | None = None,
        unit: str = "",
        **fixed,
    ) -> PlantSet:
        """One plant ``build(**fixed, name=v)`` per value; the nominal is the value nearest
        ``nominal_value`` (default the last)."""
        values = [float(v) for v in values]
        plants = tuple(build(**fixed, **{name: v}) for v in values)
        u = f" {unit}" if unit else ""
        if nominal_value:
            labels = tuple(f"{name} = {v:.4g}{u} ({v / nominal_value:.3g} x nominal)" for v in values)
        else:
            labels = tuple(f"{name} = {v:.4g}{u}" for v in values)
        nominal = (
            len(values) - 1
            if nominal_value is None
            else int(np.argmin(np.abs(np.subtract(values, nominal_value))))
        )
        return cls(plants, labels, tuple({name: v} for v in values), nominal)

    @classmethod
    def from_range(
        cls,
        build: Callable[..., LinearPlant],
        name: str,
        low: float,
        high: float,
        n: int = 3,
        *,
        nominal_value: float | None = None,
        unit: str = "",
        **fixed,
    ) -> PlantSet:
        """``n >= 2`` plants with ``name`` evenly spaced from ``low`` to ``high`` (both ends and the
        interior)."""
        if n < 2:
            raise ValueError("a range needs n >= 2 samples (its two ends at least)")
        return cls.from_values(
            build, name, np.linspace(low, high, n), nominal_value=nominal_value, unit=unit, **fixed
        )

    @classmethod
    def from_variants(
        cls,
        base: LinearPlant,
        variants: Sequence[dict],
        *,
        labels: Sequence[str] | None = None,
        nominal: int = 0,
    ) -> PlantSet:
        """Plants from ``base`` with ``A``, ``B`` and/or ``C`` replaced per variant (friction and
        disturbance columns kept); a variant ``{}`` is ``base`` itself."""
        plants, params = [], []
        for i, v in enumerate(variants):
            bad = set(v) - {"A", "B", "C"}
            if bad:
                raise ValueError(f"variant {i}: only A, B, C can vary, got {sorted(bad)}")
            plants.append(replace(base, **{k: np.asarray(val, float) for k, val in v.items()}))
            params.append({"variant": i, "changed": sorted(v)})
        labels = tuple(labels) if labels is not None else tuple(f"variant {i}" for i in range(len(plants)))
        return cls(tuple(plants), labels, tuple(params), nominal)


def plant_set_from_dict(
    section: dict,
    *,
    base: LinearPlant,
    build: Callable[..., LinearPlant] | None = None,
    parameters: dict | None = None,
) -> PlantSet:
    """A :class:`PlantSet` from the ``method.plant_set`` section of a spec.

    Two shapes::

        plant_set:                 # a physical parameter of a bundled plant
          parameter: J             # its name in the plant's parameters
          scale: [0.5, 1.0]        # multiples of its nominal value (or range: [low, high] in its units,
          n: 3                     #   or values: [...]); n samples: both ends and the interior

        plant_set:                 # variants of a linear plant
          variants:
            - {label: "J -30 %", B: [0.0, 357.1]}   # A, B and/or C replaced, the rest kept
            - {label: "J +30 %", A: [[0, 1], [0, -9.7]], B: [0.0, 192.3]}
          include_nominal: true    # the plant itself as the first member (default true)

    Parameters
    ----------
    section : dict
        The section.
    base : LinearPlant
        The spec's plant (the nominal member).
    build : callable, optional
        ``build(**{parameter: value})`` for the parameter shape (e.g.
        :func:`servosynth.plants.kim_flexible_joint`); overrides the other parameters as given.
    parameters : dict, optional
        The nominal parameter values (``scale`` multiplies these).
    """
    if "variants" in section:
        extra = set(section) - {"variants", "include_nominal"}
        if extra:
            raise ValueError(f"plant_set: unknown keys {sorted(extra)} beside variants")
        raw = list(section["variants"])
        labels = [str(v.get("label", f"variant {i + 1}")) for i, v in enumerate(raw)]
        variants = [{k: v[k] for k in ("A", "B", "C") if k in v} for v in raw]
        for i, v in enumerate(raw):
            bad = set(v) - {"label", "A", "B", "C"}
            if bad:
                raise ValueError(f"plant_set.variants[{i}]: unknown keys {sorted(bad)} (label, A, B, C)")
        if section.get("include_nominal", True):
            variants, labels = [{}, *variants], ["nominal", *labels]
        return PlantSet.from_variants(base, variants, labels=labels, nominal=0)
    if "parameter" not in section:
        raise ValueError("plant_set needs either 'parameter' (with scale, range or values) or 'variants'")
    name = section["parameter"]
    if build is None or parameters is None or name not in parameters:
        known = ", ".join(sorted(parameters or {})) or "none (a linear plant: use variants)"
        raise ValueError(f"plant_set.parameter {name!r} is not a parameter of this plant (has: {known})")
    nominal = float(parameters[name])
    given = [k for k in ("scale", "range", "values") if k in section]
    if len(given) != 1:
        raise ValueError("plant_set: give exactly one of scale, range, values")
    extra = set(section) - {"parameter", "n", given[0]}
    if extra:
        raise ValueError(f"plant_set: unknown keys {sorted(extra)}")
    if given[0] == "values":
        values = [float(v) for v in section["values"]]
    else:
        lo, hi = (float(v) for v in section[given[0]])
        if given[0] == "scale":
            lo, hi = lo * nominal, hi * nominal
        values = list(np.linspace(lo, hi, int(section.get("n", 3))))
    if any(v <= 0 for v in values) or len(values) < 1:
        raise ValueError(f"plant_set: {name} values must be positive, got {values}")
    return PlantSet.from_values(build, name, values, nominal_value=nominal)
