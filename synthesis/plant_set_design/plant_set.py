"""The plants one delayed-output design must serve, with labels and the parameters that tell them apart."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from servosynth.plants.linear import LinearPlant, as_plant

VARIABLE_MATRICES = ("A", "B", "C")
"""The matrices a variant of a linear plant may replace (friction and disturbance columns are kept)."""


@dataclass(frozen=True)
class PlantSet:
    """Plants a design must serve, with labels and the parameters that tell them apart.

    Build with :meth:`single` (one plant), :meth:`over_parameter` (a physical parameter of a plant
    family, e.g. Kim's load inertia ``J``) or :meth:`from_variants` (A, B, C variants of a linear
    plant). ``nominal`` indexes the plant the single-plant design and the simulations use.

    Parameters
    ----------
    plants : tuple of LinearPlant
        Of equal state, input and output sizes.
    labels : tuple of str
        Distinct, one per plant.
    parameters : tuple of dict
        What sets each plant apart (e.g. ``{"J": 0.15}``), one per plant.
    nominal : int
        Index of the nominal plant.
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
    def single(cls, plant: LinearPlant, label: str = "nominal") -> PlantSet:
        """The set of one plant, its own nominal."""
        return cls((plant,), (label,), ({},), 0)

    @classmethod
    def over_parameter(
        cls,
        build: Callable[..., LinearPlant],
        name: str,
        parameters: Mapping[str, float],
        *,
        values: Sequence[float] | None = None,
        scale: tuple[float, float] | None = None,
        bounds: tuple[float, float] | None = None,
        n: int = 3,
        unit: str = "",
    ) -> PlantSet:
        """One plant ``build(name=v)`` per value ``v`` of a physical parameter of a plant family.

        Give exactly one of ``values``, ``scale`` and ``bounds``. The nominal member is the value
        nearest the parameter's nominal value; each label names the value and its multiple of the
        nominal.

        Parameters
        ----------
        build : callable
            ``build(**{name: value})`` builds the plant with that value, the other parameters
            nominal (e.g. :func:`servosynth.plants.kim_flexible_joint`).
        name : str
            The parameter, a key of ``parameters``.
        parameters : mapping of str to float
            The family's nominal parameter values.
        values : sequence of float, optional
            The parameter's values, in its unit; positive.
        scale : (float, float), optional
            Lowest and highest multiple of the nominal value; ``n`` values evenly spaced (both ends
            and the interior).
        bounds : (float, float), optional
            Lowest and highest value in the parameter's unit; ``n`` values evenly spaced.
        n : int
            Values of a ``scale`` or ``bounds``, at least 2.
        unit : str
            The parameter's unit, for the labels.

        Raises
        ------
        ValueError
            ``name`` is not one of ``parameters``, not exactly one of ``values``, ``scale`` and
            ``bounds`` is given, ``n < 2`` for a span, or a value is not positive.
        """
        if name not in parameters:
            known = ", ".join(sorted(parameters)) or "none (a linear plant: use variants)"
            raise ValueError(f"{name!r} is not a parameter of this plant (has: {known})")
        nominal_value = float(parameters[name])
        given = [k for k, v in (("values", values), ("scale", scale), ("bounds", bounds)) if v is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of values, scale, bounds (got {', '.join(given) or 'none'})")
        if values is not None:
            vals = [float(v) for v in values]
        else:
            if n < 2:
                raise ValueError("a span needs n >= 2 values (its two ends at least)")
            lo, hi = (float(v) for v in (scale if scale is not None else bounds))
            if scale is not None:
                lo, hi = lo * nominal_value, hi * nominal_value
            vals = [float(v) for v in np.linspace(lo, hi, int(n))]
        if not vals or any(v <= 0 for v in vals):
            raise ValueError(f"{name} values must be positive, got {vals}")
        plants = tuple(build(**{name: v}) for v in vals)
        u = f" {unit}" if unit else ""
        if nominal_value:
            labels = tuple(f"{name} = {v:.4g}{u} ({v / nominal_value:.3g} x nominal)" for v in vals)
        else:
            labels = tuple(f"{name} = {v:.4g}{u}" for v in vals)
        nominal = int(np.argmin(np.abs(np.subtract(vals, nominal_value))))
        return cls(plants, labels, tuple({name: v} for v in vals), nominal)

    @classmethod
    def from_variants(
        cls,
        base: LinearPlant,
        variants: Sequence[Mapping[str, object]],
        *,
        labels: Sequence[str | None] | None = None,
        include_base: bool = True,
    ) -> PlantSet:
        """Plants from ``base`` with ``A``, ``B`` and/or ``C`` replaced per variant.

        Parameters
        ----------
        base : LinearPlant
            The plant the variants change; its friction and disturbance columns are kept.
        variants : sequence of mapping
            Each maps some of ``"A"``, ``"B"``, ``"C"`` to the replacing array.
        labels : sequence of str or None, optional
            One per variant; None (or a None entry) labels it ``"variant i"``, counted from 1.
        include_base : bool
            ``base`` itself as the first member, labelled ``"nominal"`` (the nominal member);
            otherwise the first variant is the nominal.

        Raises
        ------
        ValueError
            A variant names another matrix, or ``labels`` does not match ``variants``.
        """
        variants = list(variants)
        if labels is not None and len(labels) != len(variants):
            raise ValueError(f"{len(labels)} labels for {len(variants)} variants")
        names = [
            f"variant {i + 1}" if labels is None or labels[i] is None else str(labels[i])
            for i in range(len(variants))
        ]
        for i, v in enumerate(variants):
            bad = set(v) - set(VARIABLE_MATRICES)
            if bad:
                raise ValueError(
                    f"variants[{i}]: only {', '.join(VARIABLE_MATRICES)} can vary, got {sorted(bad)}"
                )
        if include_base:
            variants, names = [{}, *variants], ["nominal", *names]
        plants = tuple(replace(base, **{k: np.asarray(a, float) for k, a in v.items()}) for v in variants)
        params = tuple({"variant": i, "changed": sorted(v)} for i, v in enumerate(variants))
        return cls(plants, tuple(names), params, 0)
