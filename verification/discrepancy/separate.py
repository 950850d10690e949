"""What experiment would tell two look-alike effects apart.

For two changes of the linear plant (inertia, stiffness, input gain, time scale, viscous friction: a
fit that changes ``A`` or ``B``), both fitted to the same record: they agree where the record had
energy, so the frequency where their command-to-output responses differ most is where a new reference
(a sine, chirp or step train) should put its energy. For the nonlinear and loop effects the hint is the
regime where their signatures part, as the effect modules state it (their ``HINTS``).
"""

from __future__ import annotations

import numpy as np

from servosynth.plants.linear import LinearPlant


def _hints() -> dict[frozenset, str]:
    """Every effect's ``HINTS``, by the pair of effects they separate."""
    from servosynth.verification.discrepancy.effects import modules

    out = {}
    for name, mod in modules().items():
        for other, text in getattr(mod, "HINTS", {}).items():
            out[frozenset({name, other})] = text
    return out


def _linear_change(base, fit):
    """The plant of ``base`` with ``fit`` applied when the fit changes the plant's ``A`` or ``B`` (an
    inertia, a stiffness, a gain, a time scale, a viscous friction), else None (a loop field, a friction
    level, a gear play)."""
    from servosynth.verification.discrepancy.effects import apply_all

    if fit.candidate.plant_key is None:
        return None
    p0, p = base.build(), apply_all(base, {fit.candidate: fit.value}).build()
    if not isinstance(p, LinearPlant) or (np.array_equal(p.A, p0.A) and np.array_equal(p.B, p0.B)):
        return None
    return p


def separating_experiment(base, fit_a, fit_b) -> str:
    """One sentence: the experiment that would separate ``fit_a`` from ``fit_b`` (both on ``base``)."""
    try:
        pa, pb = _linear_change(base, fit_a), _linear_change(base, fit_b)
        w = None
        if pa is not None and pb is not None:
            w, diff, ga = _largest_difference(pa, pb)
    except (ValueError, np.linalg.LinAlgError):
        w = None
    if w is not None:
        return (
            f"a reference with energy near {w:.3g} rad/s ({w / (2 * np.pi):.3g} Hz), where the two "
            f"fitted models' command-to-output responses differ most ({100 * diff:.0f} %)"
        )
    hint = _hints().get(frozenset({fit_a.candidate.effect, fit_b.candidate.effect}))
    return hint or "a record with other reference amplitudes and directions"


def _largest_difference(pa, pb):
    w = np.logspace(-1, 3, 600)
    ga, gb = _freq(pa, w), _freq(pb, w)
    rel = np.abs(ga - gb) / np.maximum(np.maximum(np.abs(ga), np.abs(gb)), 1e-300)
    ok = np.isfinite(rel)
    if not ok.any():
        return None, 0.0, None
    i = int(np.nanargmax(np.where(ok, rel, -1)))
    return float(w[i]), float(rel[i]), ga


def _freq(p, w):
    A, B, C = p.A, p.B[:, 0], p.C[0]
    n = A.shape[0]
    return np.array([C @ np.linalg.solve(1j * wi * np.eye(n) - A, B) for wi in w])
