"""Delayed-output gains that meet step, stability and limit-cycle requirements at every plant of a set.

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints", designs
for the maximum load inertia, asks for settling within 5 s and overshoot below 20 % (section III)
and then readjusts three gains by hand against the describing function's limit cycle (section IV,
Table 1). Here all of it is one NLP over the gains ``K`` of eq (7):

    minimise   max_i J_i(K)  (epigraph: t, J_i(K) <= t)   or   mean_i J_i(K)
    subject to, at every plant i of the set,
               rho(Acl_i(K)) <= rho_max                     (Jury/modulus rows, exact gradients)
               y_i,k <= 1 + overshoot                       k T <  settling time
               1 - band <= y_i,k <= 1 + band                 k T >= settling time
               M1_i(K) <= max_limit_cycle_amplitude         (hybrid describing function)

``J_i`` is the exact cost (8) of plant ``i`` (adjoint Stein equations: exact gradient and Hessian),
``y_i,k`` the samples of its linear closed-loop unit-step response (CasADi expressions of ``K``
through ``Acl^k``, exact Jacobian and Hessian by AD; sample-wise rows rather than a soft-max, so
the limits hold exactly at the samples), and ``M1_i`` the output amplitude of the predicted stable
limit cycle (its gain derivative by the implicit function theorem,
:func:`~servosynth.synthesis.describing_function.limit_cycle_sensitivity`). When IPOPT finds no
point meeting every row, an elastic problem (one slack per requirement and plant, in units of its
limit) finds the best compromise, and its multipliers name the requirement that makes the design
impossible. :meth:`RobustDelayedOutputProblem.pareto` traces cost against the worst predicted
``M1`` by the epsilon-constraint method, warm-started point to point.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal

import numpy as np

from servosynth.plants.linear import LinearPlant, as_plant
from servosynth.synthesis.delayed_output import (
    AugmentedLoop,
    DelayedOutputController,
    DelayedOutputStructure,
)
from servosynth.synthesis.delayed_output_lq import (
    DelayedOutputProblem,
    DiscBlock,
    InitialCondition,
    default_max_spectral_radius,
)
from servosynth.synthesis.describing_function import (
    _sensitivity_at,
    friction_element,
    predict_limit_cycles,
)
from servosynth.synthesis.lyapunov import CostBlock
from servosynth.synthesis.nlp import GainNLP, IpoptDriver, IpoptRun, fd_row_hessians
from servosynth.synthesis.starts import stabilizing_starts

BACK_OFF = 1e-6
"""Relative margin by which the NLP rows sit inside each requirement's limit, so that a converged
point (IPOPT's feasibility tolerance is about 1e-8) meets the limit itself when it is checked."""

ACTIVE_TOL = 1e-4
"""Relative distance from its limit within which a constraint is at its bound (active): far above
BACK_OFF and IPOPT's tolerances, far below a margin anyone would read as slack. An interior-point
multiplier of an inactive row is small but not zero, so a multiplier alone does not make a row active."""

# --------------------------------------------------------------------------- the data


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


@dataclass(frozen=True)
class Requirements:
    """Design requirements, each optional (``None``: not asked).

    Attributes
    ----------
    overshoot : float
        Largest overshoot of the linear sampled unit-step response, fraction of the step.
    settling_time : float
        Time after which every sample stays within ``settling_band`` of the final value, s.
    settling_band : float
        Half-width of the settling band, fraction of the step.
    max_spectral_radius : float
        Closed-loop spectral-radius bound; default ``exp(-4T/settling_time)`` (else 0.99).
    max_limit_cycle_amplitude : float
        Bound on the predicted limit-cycle amplitude ``M1`` at the output (output units, V for the
        Kim joint).
    limit_cycle_cut : str
        The friction element the describing function cuts the loop at; None: every friction element
        of the plant, each bounded (the worst one decides).
    horizon : float
        Length of the constrained step response, s; default ``6 * settling_time`` (30 s without).
    max_sensitivity : float
        Bound on the sensitivity peak ``Ms = max |1/(1 + L)|`` of the loop broken at the plant
        input (``L(z) = K S (zI - A0)^-1 Bu``).
    min_gain_margin_db, min_phase_margin_deg : float
        Margins at the plant input. They are enforced through the sensitivity-peak bound they
        imply, ``GM >= Ms/(Ms - 1)`` and ``PM >= 2 asin(1/(2 Ms))`` (sufficient, so conservative),
        and checked on the exact margins.
    """

    overshoot: float | None = None
    settling_time: float | None = None
    settling_band: float = 0.02
    max_spectral_radius: float | None = None
    max_limit_cycle_amplitude: float | None = None
    limit_cycle_cut: str | None = None
    horizon: float | None = None
    max_sensitivity: float | None = None
    min_gain_margin_db: float | None = None
    min_phase_margin_deg: float | None = None

    def sensitivity_bound(self) -> float | None:
        """The tightest ``Ms`` bound asked for directly or implied by the margins (None: none)."""
        b = []
        if self.max_sensitivity is not None:
            b.append(float(self.max_sensitivity))
        if self.min_gain_margin_db is not None:
            gm = 10 ** (self.min_gain_margin_db / 20)
            b.append(gm / (gm - 1) if gm > 1 else math.inf)
        if self.min_phase_margin_deg is not None:
            b.append(1 / (2 * math.sin(math.radians(self.min_phase_margin_deg) / 2)))
        return min(b) if b else None

    def spectral_radius_bound(self, T: float) -> tuple[float, str]:
        if self.max_spectral_radius is not None:
            return float(self.max_spectral_radius), "given"
        return default_max_spectral_radius(T, self.settling_time)

    def horizon_s(self) -> float:
        if self.horizon is not None:
            return float(self.horizon)
        return 6.0 * self.settling_time if self.settling_time else 30.0


# --------------------------------------------------------------------------- blocks


class StepResponse:
    """Samples ``y_1 .. y_n`` of the unit-step response of ``Acl(K)`` and their exact derivatives.

    ``z_{k+1} = Acl z_k + Br`` from ``z_0 = 0``, ``y_k = C z_k``. By doubling,
    ``z_{k+m} = Acl^m z_k + z_m`` fills the samples in ``log2 n`` block products, and its
    derivative ``dz_{k+m} = d(Acl^m) z_k + Acl^m dz_k + dz_m`` (with
    ``d(Acl^2m) = d(Acl^m) Acl^m + Acl^m d(Acl^m)``, ``dAcl/dK_j = -Bu S_j``) gives the Jacobian.
    The Hessian of ``lam' y`` comes from the adjoint of the recursion,
    ``H = -sum_k beta_k (M_k + M_k')`` with ``M_k = S dz_k/dK`` and
    ``beta_k = sum_j lam_{k+1+j} C Acl^j Bu`` (a correlation with the impulse response). A test
    holds all of it to CasADi's AD of the step-by-step recursion. The last point is kept.
    """

    def __init__(self, loop: AugmentedLoop, n: int):
        self.loop, self.n = loop, int(n)
        self._key = None

    def _forward(self, K, derivatives: bool):
        # an unstable trial point overflows A^m: the samples go inf/NaN and IPOPT steps back from them
        with np.errstate(over="ignore", invalid="ignore"):
            return self._forward_unchecked(K, derivatives)

    def _forward_unchecked(self, K, derivatives: bool):
        key = np.asarray(K, float).tobytes()
        if key != self._key:
            self._key, self._J = key, None
            self._A = self.loop.closed_loop(K)
            if not derivatives:  # a line-search trial point needs the samples only
                Z, P = self.loop.Br[:, None].copy(), self._A
                while Z.shape[1] < self.n:
                    Z = np.hstack([Z, P @ Z + Z[:, -1:]])
                    P = P @ P
                self._y = self.loop.C @ Z[:, : self.n]
        if derivatives and self._J is None:
            lp, n, A = self.loop, self.n, self._A
            p = lp.S.shape[0]
            Z = lp.Br[:, None].copy()  # columns z_1 .. z_m
            D = np.zeros((p, A.shape[0], 1))  # dz_k/dK_j
            X = lp.Bu[:, None].copy()  # columns A^i Bu, i = 0 .. m-1 (impulse response)
            P, dP = A, -np.einsum("a,jb->jab", lp.Bu, lp.S)  # A^m and d(A^m)/dK_j
            while Z.shape[1] < n:
                D = np.concatenate([D, dP @ Z + P @ D + D[:, :, -1:]], axis=2)
                Z = np.hstack([Z, P @ Z + Z[:, -1:]])
                X = np.hstack([X, P @ X])
                dP = dP @ P + P @ dP
                P = P @ P
            self._y = lp.C @ Z[:, :n]
            self._J = (lp.C @ D[:, :, :n]).T  # (n, p)
            self._M = np.concatenate([np.zeros((1, p, p)), (lp.S @ D[:, :, : n - 1]).transpose(2, 1, 0)])
            self._h = lp.C @ X[:, :n]  # C A^i Bu
        return self

    def value(self, K):
        return self._forward(K, False)._y

    def jacobian(self, K):
        return self._forward(K, True)._J

    def hessian(self, K, lam):
        """``sum_k lam_k d2 y_k / dK2`` for ``lam`` over all ``n`` samples."""
        self._forward(K, True)
        n = self.n
        beta = np.correlate(np.asarray(lam, float), self._h, mode="full")[n - 1 :]  # sum_j lam[i+j] h[j]
        H = -np.einsum("k,kij->ij", beta, self._M)
        return H + H.T


class StepRowsBlock:
    """Rows ``rows`` of a :class:`StepResponse` with bounds, as a soft constraint block."""

    soft = True

    def __init__(self, response: StepResponse, rows, lower, upper, name, slack_scale):
        self.response, self.rows = response, np.asarray(rows, int)
        self.size = self.rows.size
        self.lower = np.broadcast_to(np.asarray(lower, float), (self.size,)).copy()
        self.upper = np.broadcast_to(np.asarray(upper, float), (self.size,)).copy()
        self.name, self.slack_scale = name, float(slack_scale)

    def value(self, K):
        return self.response.value(K)[self.rows]

    def jacobian(self, K):
        return self.response.jacobian(K)[self.rows]

    def hessian(self, K, lam):
        full = np.zeros(self.response.n)
        full[self.rows] = lam
        return self.response.hessian(K, full)


def input_loop_frequency_response(loop: AugmentedLoop, T: float, omega: np.ndarray) -> np.ndarray:
    """``g(w)``, shape ``(len(w), p)``: the loop broken at the plant input is ``L = g(w) @ K``
    (``L(z) = K S (zI - A0)^-1 Bu``, linear in the gains)."""
    N = loop.A0.shape[0]
    z = np.exp(1j * np.asarray(omega, float) * T)
    X = np.linalg.solve(
        z[:, None, None] * np.eye(N) - loop.A0, np.broadcast_to(loop.Bu, (z.size, N))[..., None]
    )
    return (loop.S @ X)[..., 0]


def input_loop_margins(loop: AugmentedLoop, K, T: float) -> dict:
    """Gain margin (dB), phase margin (deg), their frequencies and the sensitivity peak of the loop
    broken at the plant input (``control.stability_margins`` of ``K S (zI - A0)^-1 Bu``)."""
    import control

    K = np.asarray(K, float)
    sys = control.ss(loop.A0, loop.Bu.reshape(-1, 1), (K @ loop.S).reshape(1, -1), 0, T)
    with warnings.catch_warnings():  # its fallback to the frequency-response method is the accurate one
        warnings.filterwarnings("ignore", message="stability_margins: Falling back", category=UserWarning)
        gm, pm, sm, wpc, wgc, _ = control.stability_margins(sys)
    return {
        "gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else math.inf,
        "phase_margin_deg": float(pm) if np.isfinite(pm) else math.inf,
        "phase_crossover_rad_s": float(wpc),
        "gain_crossover_rad_s": float(wgc),
        "sensitivity_peak": float(1.0 / sm) if sm > 0 else math.inf,
    }


class SensitivityBlock:
    """Rows ``|1 + L(e^{jwT})|^2 >= 1/Ms^2`` on a frequency grid up to Nyquist: quadratic in the
    gains, so value, gradient and Hessian are exact (the bound holds at the grid; the reported
    margins come from the exact ones)."""

    soft = True

    def __init__(self, loop: AugmentedLoop, T: float, Ms: float, n: int = 400, name="sensitivity"):
        w = np.pi / T * np.geomspace(1e-3, 0.999, n)
        self.g = input_loop_frequency_response(loop, T, w)
        self.size, self.name = n, name
        self.lower = np.full(n, (1 - BACK_OFF) ** -2 / Ms**2)
        self.upper = np.full(n, np.inf)
        self.slack_scale = 1.0 / Ms**2
        self.omega = w

    def value(self, K):
        return np.abs(1.0 + self.g @ np.asarray(K, float)) ** 2

    def jacobian(self, K):
        return 2.0 * np.real(np.conj(1.0 + self.g @ np.asarray(K, float))[:, None] * self.g)

    def hessian(self, K, lam):
        return 2.0 * np.real(np.einsum("i,ij,ik->jk", lam, self.g, np.conj(self.g)))


class LimitCycleBlock:
    """The largest predicted stable limit-cycle amplitude ``M1`` divided by ``scale`` (one row).

    Zero, with zero gradient, where no stable intersection exists. Curvature by differences of the
    exact gradient, asked for only when the row is near active.
    """

    soft = True
    size = 1
    slack_scale = 1.0

    def __init__(self, plant, structure, scale: float, cut: str, name="limit_cycle"):
        self.plant, self.structure, self.scale, self.cut, self.name = (
            plant,
            structure,
            float(scale),
            cut,
            name,
        )
        self.lower, self.upper = np.array([-np.inf]), np.array([1.0 - BACK_OFF])
        self._key = None

    def prediction(self, K):
        key = np.asarray(K, float).tobytes()
        if key != self._key:
            c = DelayedOutputController(self.structure, np.asarray(K, float))
            stable = [p for p in predict_limit_cycles(self.plant, c, cut=self.cut) if p.stable]
            self._key, self._pred, self._grad = key, max(stable, key=lambda p: p.M1, default=None), None
        return self._pred

    def value(self, K):
        pr = self.prediction(K)
        return np.array([0.0 if pr is None else pr.M1 / self.scale])

    def jacobian(self, K):
        K = np.asarray(K, float)
        pr = self.prediction(K)
        if self._grad is None:
            if pr is None:
                self._grad, self._sens = np.zeros(K.size), None
            else:
                c = DelayedOutputController(self.structure, K)
                F = friction_element(self.plant, self.cut).level
                self._sens = _sensitivity_at(self.plant, c, pr.omega, pr.M, F, self.cut)[1]
                self._grad = self._sens.dM1_dK / self.scale
        return self._grad.reshape(1, -1)

    def _gradient_near(self, k):
        """Gradient at gains ``k`` next to the current point ``K``, at the intersection moved to
        first order, ``(w, ln M) + d(w, ln M)/dK (k - K)`` (off the exact root by O(|k - K|^2),
        so a difference quotient of these gradients is the Hessian to O(|k - K|), with no root
        solve per difference)."""
        pr, s = self._pred, self._sens
        if pr is None:
            return np.zeros((1, k.size))
        d = k - self._K
        c = DelayedOutputController(self.structure, k)
        F = friction_element(self.plant, self.cut).level
        w, M = pr.omega + s.domega_dK @ d, pr.M * np.exp(s.dlnM_dK @ d)
        return (_sensitivity_at(self.plant, c, w, M, F, self.cut)[1].dM1_dK / self.scale).reshape(1, -1)

    def row_hessians(self, K):
        K = np.asarray(K, float)
        self.jacobian(K)
        self._K = K
        return fd_row_hessians(self._gradient_near, K)

    def hessian(self, K, lam):
        return float(lam[0]) * self.row_hessians(K)[0]


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class RequirementCheck:
    """``value`` against ``limit``: an upper limit (``kind="max"``, passed when ``value <= limit``)
    or a lower one (``kind="min"``, e.g. a margin); units as the requirement."""

    value: float
    limit: float
    passed: bool
    kind: Literal["max", "min"] = "max"

    def as_dict(self) -> dict:
        return {"value": self.value, "limit": self.limit, "pass": self.passed}


@dataclass(frozen=True)
class PlantReport:
    """One plant of the set at the design's gains.

    Attributes
    ----------
    label, parameters
        From the :class:`PlantSet`.
    cost : float
        ``J`` of eq (8) at this plant.
    spectral_radius : float
        Of the sampled closed loop (plant, integrators, delay line).
    requirements : dict of str to RequirementCheck
        ``spectral_radius``, ``overshoot`` (fraction), ``settling_time`` (s, linear sampled loop,
        interpolated band exit), ``predicted_limit_cycle_amplitude`` (output units), as asked.
    predicted_limit_cycle : dict or None
        ``{omega (rad/s), M1 (output units)}`` of the largest stable predicted limit cycle (None if
        none or the plant has no friction element ``cut``).
    margins : dict
        Of the loop broken at the plant input (:func:`input_loop_margins`): ``gain_margin_db``,
        ``phase_margin_deg``, their crossover frequencies (rad/s), ``sensitivity_peak``.
    """

    label: str
    parameters: dict
    cost: float
    spectral_radius: float
    requirements: dict
    predicted_limit_cycle: dict | None
    margins: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements.values())

    def as_dict(self) -> dict:
        return {
            "label": self.label,
            "parameters": dict(self.parameters),
            "cost": self.cost,
            "spectral_radius": self.spectral_radius,
            "requirements": {k: r.as_dict() for k, r in self.requirements.items()},
            "predicted_limit_cycle": self.predicted_limit_cycle,
            "margins": dict(self.margins),
        }


@dataclass(frozen=True)
class Binding:
    """A constraint the optimum leans on: its multiplier (per unit of the scaled row) and where."""

    requirement: str
    plant: str
    multiplier: float
    where: str

    def as_dict(self) -> dict:
        return {
            "requirement": self.requirement,
            "plant": self.plant,
            "multiplier": self.multiplier,
            "where": self.where,
        }


@dataclass(frozen=True)
class RobustResult:
    """Outcome of :meth:`RobustDelayedOutputProblem.solve`.

    ``success`` means IPOPT converged (``status``) *and* every requirement holds at every plant
    (``feasible``). An infeasible result carries the best compromise found by the elastic problem
    (``compromise=True``): its gains minimise the total violation, ``binding`` names the
    requirements that cause it and ``verdict`` says it in words.
    """

    controller: DelayedOutputController
    objective: str
    objective_value: float
    plants: tuple[PlantReport, ...]
    worst_plant: str
    feasible: bool
    success: bool
    compromise: bool
    status: str
    iterations: int
    binding: tuple[Binding, ...]
    gradient_norm: float
    lagrangian_gradient_norm: float
    verdict: str
    wall_time_s: float
    n_starts: int
    n_converged: int
    starts: tuple[dict, ...] = field(default=(), repr=False)

    @property
    def gains(self) -> dict[str, float]:
        return self.controller.gains_dict()

    def plant(self, label: str) -> PlantReport:
        return next(p for p in self.plants if p.label == label)

    def as_dict(self) -> dict:
        return {
            "gains": self.gains,
            "objective": self.objective,
            "objective_value": self.objective_value,
            "worst_plant": self.worst_plant,
            "feasible": self.feasible,
            "success": self.success,
            "compromise": self.compromise,
            "verdict": self.verdict,
            "plant_set": [p.as_dict() for p in self.plants],
            "binding": [b.as_dict() for b in self.binding],
            "solver": {
                "name": "ipopt",
                "status": self.status,
                "iterations": self.iterations,
                "gradient_norm": self.gradient_norm,
                "lagrangian_gradient_norm": self.lagrangian_gradient_norm,
                "n_starts": self.n_starts,
                "n_converged": self.n_converged,
                "wall_time_s": self.wall_time_s,
            },
        }


@dataclass(frozen=True)
class ParetoPoint:
    """One design of the front: the bound on the worst predicted ``M1`` it was solved with (None at
    the cost-optimal end), its worst-case (or mean) cost and worst ``M1``."""

    M1_bound: float | None
    objective_value: float
    worst_M1: float
    result: RobustResult

    @property
    def gains(self) -> dict[str, float]:
        return self.result.gains


@dataclass(frozen=True)
class ParetoFront:
    """Cost against worst predicted limit-cycle amplitude, from the cost optimum to the smallest
    ``M1`` the requirements allow (:meth:`RobustDelayedOutputProblem.pareto`)."""

    points: tuple[ParetoPoint, ...]
    wall_time_s: float
    note: str = ""
    """Why the front is shorter than asked, or how its far end was found (empty: nothing to say)."""

    def table(self) -> list[dict]:
        return [
            {
                "M1_bound": p.M1_bound,
                "objective_value": p.objective_value,
                "worst_M1": p.worst_M1,
                "success": p.result.success,
                "status": p.result.status,
                "gains": p.gains,
            }
            for p in self.points
        ]

    def plot(self, ax=None):
        """Cost against worst predicted ``M1``."""
        import matplotlib.pyplot as plt

        fig = ax.figure if ax is not None else plt.figure(figsize=(6, 4))
        ax = ax or fig.add_subplot()
        ok = [p for p in self.points if p.result.success]
        ax.plot([p.worst_M1 for p in ok], [p.objective_value for p in ok], "o-")
        ax.set_xlabel("worst predicted limit-cycle amplitude M1")
        ax.set_ylabel("cost")
        ax.set_title("Pareto front: cost against predicted limit cycle")
        return fig


# --------------------------------------------------------------------------- the problem


def step_figures(y: np.ndarray, T: float, band: float) -> tuple[float, float]:
    """Overshoot (fraction) and settling time (s) of unit-step samples ``y[k] = y(kT)`` from 0,
    as ``servosynth.verification.checks.step_metrics`` measures them (band exit interpolated)."""
    overshoot = max(0.0, float(np.max(y)) - 1.0)
    out = np.flatnonzero(np.abs(y - 1.0) > band)
    if out.size == 0:
        return overshoot, 0.0
    i = int(out[-1])
    if i == y.size - 1:
        return overshoot, math.inf
    lvl = 1.0 + band if y[i] > 1.0 else 1.0 - band
    return overshoot, float((i + (lvl - y[i]) / (y[i + 1] - y[i])) * T)


@dataclass(frozen=True)
class RobustDelayedOutputProblem:
    """Delayed-output gains for a set of plants under requirements, as data; :meth:`solve` it.

    Parameters
    ----------
    plant_set : PlantSet
    structure : DelayedOutputStructure
    Q, R, initial_condition
        The cost (8) of every plant, as :class:`~servosynth.synthesis.delayed_output_lq.DelayedOutputProblem`.
    requirements : Requirements
    objective : {"worst", "mean"}
        Worst (epigraph) or mean cost over the set.
    """

    plant_set: PlantSet
    structure: DelayedOutputStructure
    Q: np.ndarray
    R: float = 1.0
    initial_condition: InitialCondition = "relaxed"
    requirements: Requirements = Requirements()
    objective: Literal["worst", "mean"] = "worst"

    def __post_init__(self):
        if self.objective not in ("worst", "mean"):
            raise ValueError(f"objective must be 'worst' or 'mean', got {self.objective!r}")
        r = self.requirements
        for name in ("overshoot", "settling_time", "max_limit_cycle_amplitude"):
            v = getattr(r, name)
            if v is not None and not v > 0:
                raise ValueError(f"requirements.{name} must be positive, got {v}")
        if r.max_limit_cycle_amplitude is not None:
            for lab, p in zip(self.plant_set.labels, self.plant_set.plants, strict=True):
                if not p.friction:
                    raise ValueError(f"plant {lab!r}, limit-cycle bound: has no friction element")
                if r.limit_cycle_cut is not None:
                    try:
                        friction_element(p, r.limit_cycle_cut)
                    except ValueError as exc:
                        raise ValueError(f"plant {lab!r}, limit-cycle bound: {exc}") from None

    def cuts(self, plant) -> tuple[str, ...]:
        """The friction elements whose predicted limit cycle is bounded: ``limit_cycle_cut``, else
        every element of ``plant`` (none where the plant lacks the named one)."""
        cut = self.requirements.limit_cycle_cut
        if cut is None:
            return tuple(fe.name for fe in plant.friction)
        try:
            return (friction_element(plant, cut).name,)
        except ValueError:
            return ()

    @property
    def rmax(self) -> float:
        return self.requirements.spectral_radius_bound(self.structure.T)[0]

    @cached_property
    def members(self) -> tuple[DelayedOutputProblem, ...]:
        """One single-plant problem per plant (its loop, cost and spectral-radius bound)."""
        return tuple(
            DelayedOutputProblem(p, self.structure, self.Q, self.R, self.initial_condition, self.rmax)
            for p in self.plant_set.plants
        )

    @cached_property
    def _responses(self) -> tuple[StepResponse, ...]:
        n = int(math.ceil(self.requirements.horizon_s() / self.structure.T))
        return tuple(StepResponse(m.loop, n) for m in self.members)

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self, K) -> tuple[PlantReport, ...]:
        """Every plant's cost, spectral radius, requirement checks and predicted limit cycle at ``K``."""
        K = np.asarray(K, float)
        r, T = self.requirements, self.structure.T
        rmax = self.rmax
        n_long = int(math.ceil(max(30.0, r.horizon_s()) / T)) + 1
        reports = []
        c = DelayedOutputController(self.structure, K)
        for lab, par, m in zip(self.plant_set.labels, self.plant_set.parameters, self.members, strict=True):
            rho = m.loop.spectral_radius(K)
            checks = {"spectral_radius": RequirementCheck(rho, rmax, bool(rho <= rmax))}
            if rho < 1.0:
                os_, ts = step_figures(m.loop.step_response(K, n_long), T, r.settling_band)
            else:
                os_, ts = math.inf, math.inf
            if r.overshoot is not None:
                checks["overshoot"] = RequirementCheck(os_, r.overshoot, bool(os_ <= r.overshoot))
            if r.settling_time is not None:
                checks["settling_time"] = RequirementCheck(ts, r.settling_time, bool(ts <= r.settling_time))
            lc = None
            cuts = self.cuts(m.plant)
            if rho < 1.0 and cuts:
                stable = [p for cut in cuts for p in predict_limit_cycles(m.plant, c, cut=cut) if p.stable]
                worst = max(stable, key=lambda p: p.M1, default=None)
                M1 = 0.0 if worst is None else worst.M1
                if worst is not None:
                    lc = {"omega": worst.omega, "M1": worst.M1, "element": worst.element}
                if r.max_limit_cycle_amplitude is not None:
                    lim = r.max_limit_cycle_amplitude
                    checks["predicted_limit_cycle_amplitude"] = RequirementCheck(M1, lim, bool(M1 <= lim))
            elif r.max_limit_cycle_amplitude is not None:
                checks["predicted_limit_cycle_amplitude"] = RequirementCheck(
                    math.inf, r.max_limit_cycle_amplitude, False
                )
            margins = input_loop_margins(m.loop, K, T) if rho < 1.0 else {}
            ms = margins.get("sensitivity_peak", math.inf)
            if r.max_sensitivity is not None:
                checks["sensitivity_peak"] = RequirementCheck(
                    ms, r.max_sensitivity, bool(ms <= r.max_sensitivity)
                )
            if r.min_gain_margin_db is not None:  # a lower limit: checked as -GM <= -limit
                gm = margins.get("gain_margin_db", -math.inf)
                checks["gain_margin_db"] = RequirementCheck(
                    gm, r.min_gain_margin_db, bool(gm >= r.min_gain_margin_db), "min"
                )
            if r.min_phase_margin_deg is not None:
                pm = margins.get("phase_margin_deg", -math.inf)
                checks["phase_margin_deg"] = RequirementCheck(
                    pm, r.min_phase_margin_deg, bool(pm >= r.min_phase_margin_deg), "min"
                )
            reports.append(PlantReport(lab, dict(par), m.cost(K), rho, checks, lc, margins))
        return tuple(reports)

    # -- the NLP -------------------------------------------------------------------------------
    def _constraint_blocks(self, *, limit_cycle: bool = True) -> list:
        r, T = self.requirements, self.structure.T
        blocks = []
        q = min(4, self.members[0].loop.A0.shape[0] - 2)
        for lab, m, resp in zip(self.plant_set.labels, self.members, self._responses, strict=True):
            blocks.append(_tag(DiscBlock(m.loop, self.rmax * (1 - BACK_OFF), q), "spectral_radius", lab))
            k = np.arange(1, resp.n + 1)
            ks = math.floor(r.settling_time / T + 1e-9) if r.settling_time is not None else resp.n + 1
            if r.overshoot is not None:
                # after the settling time the band rows bound the overshoot too, unless it is tighter
                tighter = r.settling_time is None or r.overshoot < r.settling_band
                rows = np.arange(resp.n) if tighter else np.flatnonzero(k < ks)
                up = 1.0 + r.overshoot * (1 - BACK_OFF)
                blk = StepRowsBlock(resp, rows, -np.inf, up, "overshoot", r.overshoot)
                blocks.append(_tag(blk, "overshoot", lab))
            if r.settling_time is not None:
                rows = np.flatnonzero(k >= ks)
                bnd = r.settling_band * (1 - BACK_OFF)
                blk = StepRowsBlock(resp, rows, 1.0 - bnd, 1.0 + bnd, "settling_time", r.settling_band)
                blocks.append(_tag(blk, "settling_time", lab))
            if limit_cycle and r.max_limit_cycle_amplitude is not None:
                for cut in self.cuts(m.plant):  # one row per element: each smooth, the worst binds
                    blk = LimitCycleBlock(m.plant, self.structure, r.max_limit_cycle_amplitude, cut)
                    blocks.append(_tag(blk, "predicted_limit_cycle_amplitude", lab))
            if r.sensitivity_bound() is not None:
                blocks.append(
                    _tag(SensitivityBlock(m.loop, T, r.sensitivity_bound()), "sensitivity_peak", lab)
                )
        return blocks

    def _starts(self, n_starts, seed, initial_gains) -> list[np.ndarray]:
        """Stable at every plant: ``initial_gains``, the nominal single-plant optimum (a warm start
        from the related problem), then perturbations of it."""
        ok = [m.loop for m in self.members]

        def stable_everywhere(k):
            return all(lp.spectral_radius(k) < 1.0 for lp in ok)

        starts = []
        if initial_gains is not None and stable_everywhere(np.asarray(initial_gains, float)):
            starts.append(np.asarray(initial_gains, float))
        nom = self.members[self.plant_set.nominal]
        if len(starts) < n_starts:
            single = nom.solve(n_starts=1, seed=seed, initial_gains=initial_gains)
            if stable_everywhere(single.controller.gains):
                starts.append(single.controller.gains)
        if len(starts) < n_starts:
            centre = starts[0] if starts else None
            more = stabilizing_starts(
                nom.loop, n_starts + 4, self.rmax, seed=seed, initial=centre, cost=nom.quadratic_cost
            )
            starts += [k for k in more[1:] if stable_everywhere(k)][: n_starts - len(starts)]
        if not starts:
            raise ValueError("found no start gains that keep every plant of the set stable")
        return starts

    def _run(self, costs, constraints, objective, starts, *, max_iter, tol, elastic=False):
        nlp = GainNLP(
            self.structure.n_gains,
            costs,
            constraints,
            objective=objective,
            weights=np.full(len(costs), 1.0 / len(costs)),
            elastic=elastic,
        )
        opts = {"max_iter": max_iter, "tol": tol, "acceptable_iter": 0, "mu_strategy": "adaptive"}
        driver = IpoptDriver(nlp, opts)
        runs = []
        for k0 in starts:
            x0 = np.zeros(nlp.n_x)
            x0[: nlp.p] = k0
            if nlp.epigraph:
                x0[nlp.p] = np.max(nlp.cost_values(k0)) * (1 + 1e-3)
            if elastic:
                viol = []
                for b in nlp.soft_blocks:
                    v = np.asarray(b.value(k0), float)
                    over = np.maximum(v - b.upper, b.lower - v)
                    viol.append(max(0.0, float(np.max(over, initial=0.0))) / b.slack_scale + 1e-3)
                x0[nlp.n_x - nlp.n_s :] = viol
            try:
                run = driver.solve(x0, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
            except RuntimeError as exc:
                runs.append((k0, None, f"error: {exc}"))
                continue
            runs.append((k0, run, run.status))
        return nlp, runs

    def solve(
        self,
        *,
        n_starts: int = 3,
        seed: int = 0,
        initial_gains=None,
        max_iter: int = 300,
        tol: float = 1e-8,
        max_limit_cycle_amplitude: float | None = None,
    ) -> RobustResult:
        """Multi-start IPOPT; the best design that meets every requirement, else the best compromise.

        Parameters
        ----------
        n_starts : int
            Starts: ``initial_gains``, the nominal single-plant optimum, perturbations of it.
        max_limit_cycle_amplitude : float, optional
            Overrides ``requirements.max_limit_cycle_amplitude`` (the Pareto sweep's bound).
        """
        t0 = time.perf_counter()
        prob = self
        if max_limit_cycle_amplitude is not None:
            prob = replace(
                self,
                requirements=replace(self.requirements, max_limit_cycle_amplitude=max_limit_cycle_amplitude),
            )
            prob.__dict__["members"] = self.members  # same plants: share the loops and caches
            prob.__dict__["_responses"] = self._responses
        starts = prob._starts(n_starts, seed, initial_gains)
        scale = max(self.members[self.plant_set.nominal].cost(starts[0]), 1e-12)
        costs = [
            _tag(CostBlock(m.quadratic_cost, scale), "cost", lab)
            for lab, m in zip(self.plant_set.labels, self.members, strict=True)
        ]
        blocks = prob._constraint_blocks()
        nlp, runs = prob._run(costs, blocks, self.objective, starts, max_iter=max_iter, tol=tol)
        return prob._result(nlp, runs, scale, blocks, max_iter, tol, t0)

    def _result(self, nlp, runs, scale, blocks, max_iter, tol, t0, objective_kind=None) -> RobustResult:
        records, best = [], None
        for k0, run, status in runs:
            if run is None:
                records.append({"start": np.asarray(k0).tolist(), "status": status, "success": False})
                continue
            K = run.x[: nlp.p]
            reps = self.evaluate(K)
            feasible = all(p.passed for p in reps)
            val = self._objective_value(reps)
            rec = {
                "start": np.asarray(k0).tolist(),
                "gains": K.tolist(),
                "objective_value": val,
                "status": run.status,
                "iterations": run.iterations,
                "success": bool(run.success and feasible),
                "feasible": feasible,
            }
            records.append(rec)
            key = (not rec["success"], not feasible, val)
            if best is None or key < best[0]:
                best = (key, run, reps, rec)
        if best is None:
            raise RuntimeError("every IPOPT start failed: " + "; ".join(r["status"] for r in records))
        _, run, reps, rec = best
        compromise = False
        total_iter = sum(r.get("iterations", 0) for r in records)
        if not rec["feasible"]:
            # phase 1: the elastic problem (least total violation) from the best point; if it finds
            # a point meeting every requirement, phase 2 solves the design problem from there,
            # else the elastic optimum is the best compromise and its multipliers say what binds
            e_nlp, e_runs = self._run(
                nlp.costs, blocks, nlp.objective, [run.x[: nlp.p]], max_iter=max_iter, tol=tol, elastic=True
            )
            e_run = e_runs[0][1]
            if e_run is not None:
                total_iter += e_run.iterations
                e_reps = self.evaluate(e_run.x[: nlp.p])
                again = None
                if all(p.passed for p in e_reps):
                    again = self._run(
                        nlp.costs, blocks, nlp.objective, [e_run.x[: nlp.p]], max_iter=max_iter, tol=tol
                    )[1][0][1]
                if again is not None:
                    total_iter += again.iterations
                    a_reps = self.evaluate(again.x[: nlp.p])
                if again is not None and all(p.passed for p in a_reps):
                    run, reps = again, a_reps
                    records.append(
                        {
                            "start": "phase 1 (elastic)",
                            "gains": run.x[: nlp.p].tolist(),
                            "status": run.status,
                            "iterations": run.iterations,
                            "success": run.success,
                            "feasible": True,
                        }
                    )
                else:
                    compromise, nlp, run, reps = True, e_nlp, e_run, e_reps
        K = run.x[: nlp.p]
        feasible = all(p.passed for p in reps)
        success = bool(run.success and feasible and not compromise)
        binding = _binding(nlp, run)
        gJ, gL = _kkt(nlp, run)
        worst = max(reps, key=lambda p: p.cost)
        verdict = _verdict(reps, feasible, success, compromise, run.status, binding)
        return RobustResult(
            controller=DelayedOutputController(self.structure, K),
            objective=objective_kind or self.objective,
            objective_value=_worst_M1_of(reps)
            if objective_kind == "limit_cycle"
            else self._objective_value(reps),
            plants=reps,
            worst_plant=worst.label,
            feasible=feasible,
            success=success,
            compromise=compromise,
            status=run.status,
            iterations=total_iter,
            binding=binding,
            gradient_norm=gJ,
            lagrangian_gradient_norm=gL,
            verdict=verdict,
            wall_time_s=time.perf_counter() - t0,
            n_starts=len(records),
            n_converged=sum(1 for r in records if r["success"]),
            starts=tuple(records),
        )

    def _objective_value(self, reps) -> float:
        c = [p.cost for p in reps]
        return float(max(c) if self.objective == "worst" else np.mean(c))

    # -- second objective: the limit cycle -----------------------------------------------------
    def min_limit_cycle(self, *, initial_gains=None, max_iter: int = 300, tol: float = 1e-8) -> RobustResult:
        """Gains minimising the worst predicted ``M1`` over the set subject to the other requirements
        (the far end of the Pareto front)."""
        t0 = time.perf_counter()
        r = self.requirements
        start = [np.asarray(initial_gains, float)] if initial_gains is not None else self._starts(1, 0, None)
        ref = max(r.max_limit_cycle_amplitude or 0.0, 1e-3)
        m1 = [
            _tag(LimitCycleBlock(m.plant, self.structure, ref, cut), "predicted_limit_cycle_amplitude", lab)
            for lab, m in zip(self.plant_set.labels, self.members, strict=True)
            for cut in self.cuts(m.plant)
        ]
        if not m1:
            raise ValueError("no plant of the set has a friction element, so there is no limit cycle")
        blocks = self._constraint_blocks(limit_cycle=False)
        nlp, runs = self._run(m1, blocks, "worst", start, max_iter=max_iter, tol=tol)
        return self._result(nlp, runs, ref, blocks, max_iter, tol, t0, objective_kind="limit_cycle")

    def pareto(
        self,
        n_points: int = 5,
        *,
        initial_gains=None,
        n_starts: int = 1,
        max_iter: int = 300,
        tol: float = 1e-8,
    ) -> ParetoFront:
        """``n_points`` designs from the cost optimum (no limit-cycle bound) to the smallest worst
        ``M1`` the other requirements allow, epsilon-constraint bounds evenly spaced between; each
        solve starts from the previous design.

        The least ``M1`` may be zero (gains with no stable limit cycle predicted), or the search for
        it may fail; either way the front aims at zero, and its far end is solved with a bound a
        thousandth of the cost optimum's ``M1`` (never "M1 <= 0"). Where the cost optimum predicts no
        cycle, or the search finds no smaller one, the front is that one point and ``note`` says why.
        """
        t0 = time.perf_counter()
        free = replace(self, requirements=replace(self.requirements, max_limit_cycle_amplitude=None))
        free.__dict__["members"] = self.members
        free.__dict__["_responses"] = self._responses
        a = free.solve(initial_gains=initial_gains, n_starts=n_starts, max_iter=max_iter, tol=tol)
        m_a = _worst_M1(a)
        pts = [ParetoPoint(None, a.objective_value, m_a, a)]
        if not m_a > 0:
            note = "the cost optimum predicts no stable limit cycle: nothing to trade"
            return ParetoFront(tuple(pts), time.perf_counter() - t0, note)
        b = self.min_limit_cycle(initial_gains=a.controller.gains, max_iter=max_iter, tol=tol)
        # a failed search's M1 (say at gains it left unstable) is no floor: aim at zero instead
        m_b = _worst_M1(b) if b.success else 0.0
        if not m_b < m_a:
            note = (
                f"the least-M1 search found no design below the cost optimum's M1 {m_a:.4g} "
                "(a local search result, not a proof)"
            )
            return ParetoFront(tuple(pts), time.perf_counter() - t0, note)
        prev = a
        for eps in np.linspace(m_a, m_b, n_points)[1:-1]:
            res = self.solve(
                max_limit_cycle_amplitude=float(eps),
                initial_gains=prev.controller.gains,
                n_starts=1,
                max_iter=max_iter,
                tol=tol,
            )
            pts.append(ParetoPoint(float(eps), res.objective_value, _worst_M1(res), res))
            if res.success:
                prev = res
        # the far end: least cost at (just above, the rows sit BACK_OFF inside) the least M1; if even
        # that is out of reach from there, the least-M1 design itself. M1 falls to zero by a jump (the
        # stable cycle meets the unstable one and both vanish), so a small positive bound asks for
        # "no cycle" without a zero limit.
        bound = m_b * (1 + 1e-4) if m_b > 0 else 1e-3 * m_a
        res = self.solve(
            max_limit_cycle_amplitude=bound,
            initial_gains=(b if b.success else prev).controller.gains,
            n_starts=1,
            max_iter=max_iter,
            tol=tol,
        )
        if not res.success and b.success:
            res = replace(b, objective="worst" if self.objective == "worst" else "mean")
            res = replace(res, objective_value=self._objective_value(res.plants))
        pts.append(ParetoPoint(bound, res.objective_value, _worst_M1(res), res))
        note = ""
        if not b.success:
            note = f"the least-M1 search did not converge ({b.status}); the front aims at M1 0"
        return ParetoFront(tuple(pts), time.perf_counter() - t0, note)


def _worst_M1_of(reps) -> float:
    return max((p.predicted_limit_cycle or {"M1": 0.0})["M1"] for p in reps)


def _worst_M1(res: RobustResult) -> float:
    return _worst_M1_of(res.plants)


def _tag(block, requirement: str, plant: str):
    block.requirement, block.plant_label = requirement, plant
    return block


def _binding(nlp: GainNLP, run: IpoptRun) -> tuple[Binding, ...]:
    """Constraints at their bound (within :data:`ACTIVE_TOL`) with a multiplier above 1e-6 of the
    largest one, largest first."""
    out = []
    lam, g = run.lam_g, run.g
    K = run.x[: nlp.p]

    def at_bound(i: int, scale: float) -> bool:
        gap = min(abs(g[i] - nlp.lbg[i]), abs(nlp.ubg[i] - g[i]))
        return bool(gap <= ACTIVE_TOL * scale)

    if nlp.epigraph:
        t = abs(float(run.x[nlp.p]))
        for i, c in enumerate(nlp.costs):
            if lam[i] > 1e-6 and at_bound(i, max(t, 1e-300)):
                out.append(
                    Binding(
                        "worst_case_cost" if c.requirement == "cost" else c.requirement,
                        c.plant_label,
                        float(lam[i]),
                        "epigraph",
                    )
                )
    for b, (rows, ent, _, _) in zip(nlp.constraints, nlp._layout, strict=True):
        lb = lam[rows]
        if lb.size == 0:
            continue
        j = int(np.argmax(np.abs(lb)))
        if isinstance(b, DiscBlock):  # Jury rows have no unit of their own: judge the radius itself
            active = b.loop.spectral_radius(K) >= b.rmax * (1 - ACTIVE_TOL)
        else:
            active = at_bound(rows.start + j, abs(getattr(b, "slack_scale", 1.0)))
        if not active:
            continue
        where = ""
        if isinstance(b, StepRowsBlock):
            where = f"sample {b.rows[ent[j]] + 1}"
        elif isinstance(b, DiscBlock):
            where = "Jury row" if ent[j] < 3 else f"mode {ent[j] - 2}"
        elif isinstance(b, LimitCycleBlock):
            where = f"{b.cut} friction"
        out.append(Binding(b.requirement, b.plant_label, float(abs(lb[j])), where))
    top = max((b.multiplier for b in out), default=0.0)
    return tuple(
        sorted(
            (b for b in out if b.multiplier > 1e-6 * max(top, 1e-300) and b.multiplier > 1e-8),
            key=lambda b: -b.multiplier,
        )
    )


def _kkt(nlp: GainNLP, run: IpoptRun) -> tuple[float, float]:
    """Norms of the objective gradient and of the Lagrangian gradient (IPOPT's multipliers)."""
    gf = nlp.grad_f(run.x)
    gL = gf + run.lam_g @ nlp.jac_g(run.x) + run.lam_x
    return float(np.linalg.norm(gf)), float(np.linalg.norm(gL))


def _verdict(reps, feasible, success, compromise, status, binding) -> str:
    if success:
        return (
            "every requirement holds at every plant of the set "
            "(the linear sampled loop; verify checks the nonlinear one)"
        )
    failed = [
        f"{k} at {p.label} ({r.value:.4g} {'>' if r.kind == 'max' else '<'} {r.limit:.4g})"
        for p in reps
        for k, r in p.requirements.items()
        if not r.passed
    ]
    names = sorted({b.requirement for b in binding if b.requirement not in ("worst_case_cost",)})
    if compromise:
        return (
            f"found no gains meeting every requirement ({status}); best compromise found violates "
            + "; ".join(failed)
            + (f"; binding: {', '.join(names)}" if names else "")
            + ". This is a local search result, not a proof: relax a limit or change the structure."
        )
    if feasible:
        return f"requirements hold but IPOPT stopped with {status}: not a certified optimum"
    return f"IPOPT stopped with {status}; violated: " + "; ".join(failed)
