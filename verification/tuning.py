"""Automatic gain readjustment that shrinks the predicted friction limit cycle (Kim, section IV).

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints",
section IV readjusts K1, K5, K6 by hand (Table 1, L1 -> L2 -> L3) to move ``L(jw)`` up the
``-1/N(M)`` locus. :func:`readjust_gains` does it automatically:

    minimise   M1(K)                      (output amplitude of the stable predicted limit cycle)
    subject to rho(Acl(K)) <= rho_max     (linear sampled-data loop of the augmented plant)
               overshoot(K) <= 20 %, settling_time(K) <= 5 s   (linear closed-loop step)

Why derivative-free (Nelder-Mead on an exact penalty, restarted) and not CasADi: ``M1`` comes from
a root of ``1 + N(M) L(jw) = 0``; it is smooth only while that intersection exists and stays
unique, and it drops to 0 when the intersection disappears. The objective takes the worst of the
stable intersections, the settling time is the last exit of a tolerance band (it jumps when a
different peak becomes the last one) and the spectral radius is a max of eigenvalue moduli, so
gradients are undefined exactly where the optimum sits (on the constraint boundary). A gradient
method would need implicit differentiation through the root solve and a smoothed settling time;
with 3-6 gains and ~10 ms per evaluation a simplex search costs about a second. The exact penalty
``M1/M1_0 + mu * sum(max(0, g_i))`` (scaled constraints) lets it start from an infeasible design
(eq (11) overshoots 28 % on the linear loop). The describing function is approximate, so the result
is confirmed by simulating the sticking-friction loop (:mod:`servosynth.verification.sampled`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from servosynth.plants.linear import as_plant
from servosynth.synthesis.delayed_output import DelayedOutputController, augment
from servosynth.synthesis.describing_function import LimitCyclePrediction, predict_limit_cycles

PENALTY = 10.0
"""Weight of the scaled constraint violations relative to ``M1/M1_0`` (exact for weights above the
multipliers; checked a posteriori: the result reports any violation)."""


@dataclass(frozen=True)
class LoopMetrics:
    """Linear closed-loop and describing-function figures of one gain set.

    Attributes
    ----------
    gains : dict
        ``K1 ..``.
    spectral_radius : float
        Of the closed-loop matrix of plant + integrators + delay line (sampled).
    overshoot : float
        Step overshoot of the sampled output, fraction of the step.
    settling_time : float
        Time after which the sampled step response stays in the band, s (interpolated between
        samples; ``inf`` when unstable or not settled within the horizon).
    predictions : tuple of LimitCyclePrediction
        All intersections of ``L(jw)`` and ``-1/N(M)``, the loop cut at each friction element in turn
        (empty when unstable).
    """

    gains: dict
    spectral_radius: float
    overshoot: float
    settling_time: float
    predictions: tuple[LimitCyclePrediction, ...] = field(default=(), repr=False)

    @property
    def M1(self) -> float:
        """Largest output amplitude among stable predicted limit cycles (0 if none)."""
        return max((p.M1 for p in self.predictions if p.stable), default=0.0)

    @property
    def prediction(self) -> LimitCyclePrediction | None:
        stable = [p for p in self.predictions if p.stable]
        return max(stable, key=lambda p: p.M1) if stable else None


def _step_metrics(loop, K, T, band, horizon) -> tuple[float, float]:
    n = int(np.ceil(horizon / T)) + 1
    y = loop.step_response(K, n)
    overshoot = max(float(y.max()) - 1.0, 0.0)
    out = np.flatnonzero(np.abs(y - 1.0) > band)
    if out.size == 0:
        return overshoot, 0.0
    k = out[-1]
    if k == n - 1:
        return overshoot, np.inf
    e0, e1 = abs(y[k] - 1.0) - band, abs(y[k + 1] - 1.0) - band
    return overshoot, float((k + e0 / (e0 - e1)) * T)


def evaluate_gains(
    plant,
    controller: DelayedOutputController,
    *,
    settling_band: float = 0.02,
    horizon: float = 30.0,
    loop=None,
) -> LoopMetrics:
    """Spectral radius, step overshoot and settling time of the linear loop, and the DF prediction.

    Parameters
    ----------
    plant : plants.linear.LinearPlant
    controller : DelayedOutputController
    settling_band : float
        Half-width of the settling band, fraction of the step.
    horizon : float
        Step-response length, s.
    loop : AugmentedLoop, optional
        Precomputed :func:`servosynth.synthesis.delayed_output.augment` of the plant (saves a ZOH).
    """
    plant = as_plant(plant)
    s = controller.structure
    if loop is None:
        Phi, Gamma = plant.discretize(s.T)
        loop = augment(Phi, Gamma, plant.C, s)
    K = controller.gains
    rho = loop.spectral_radius(K)
    if rho >= 1.0:
        return LoopMetrics(controller.gains_dict(), rho, np.inf, np.inf, ())
    overshoot, ts = _step_metrics(loop, K, s.T, settling_band, horizon)
    preds = tuple(
        p for fe in plant.friction for p in predict_limit_cycles(plant, controller, cut=fe.name).predictions
    )
    return LoopMetrics(controller.gains_dict(), rho, overshoot, ts, preds)


def simulated_limit_cycle(
    plant, controller, *, step_amplitude: float = 0.2, t_final: float = 90.0, tail_fraction: float = 0.3
):
    """Limit cycle in the tail of the simulated step response (sticking friction, ZOH controller).

    The paper's experiment is a 0.2 V step (Fig. 4(a)). Returns the
    :class:`~servosynth.verification.checks.LimitCycle` of
    :func:`~servosynth.verification.checks.detect_limit_cycle`.
    """
    from servosynth.verification.checks import detect_limit_cycle
    from servosynth.verification.references import Step
    from servosynth.verification.sampled import simulate

    sol = simulate(plant, controller, Step(step_amplitude), t_final)
    return detect_limit_cycle(sol.t, sol.y, tail_fraction=tail_fraction)


@dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`readjust_gains`.

    Attributes
    ----------
    gains : dict
        Readjusted ``K1 ..``.
    free : tuple of str
        Gains that were varied (the others kept their initial values).
    before, after : LoopMetrics
        Linear-loop and predicted figures of the initial and readjusted gains.
    simulated_before, simulated_after : LimitCycle or None
        Simulated tail limit cycles (None when simulation was not requested).
    max_spectral_radius, overshoot_max, settling_time_max : float
        The constraints (fraction, s); ``margin`` says why that spectral radius.
    status : str
        Optimiser message; ``success`` also requires every constraint to hold at the result.
    iterations, n_evaluations : int
        Nelder-Mead iterations and objective evaluations over all restarts.
    active_constraints : tuple of str
        Constraints within 1 % (scaled) of their limit at the result.
    """

    gains: dict
    initial_gains: dict
    free: tuple[str, ...]
    before: LoopMetrics
    after: LoopMetrics
    simulated_before: object
    simulated_after: object
    max_spectral_radius: float
    margin: str
    overshoot_max: float
    settling_time_max: float
    status: str
    success: bool
    iterations: int
    n_evaluations: int
    restarts: int
    active_constraints: tuple[str, ...]
    wall_time_s: float
    method: str = "Nelder-Mead on an exact penalty"

    @property
    def predicted_before(self) -> float:
        return self.before.M1

    @property
    def predicted_after(self) -> float:
        return self.after.M1

    def plot(self, plant=None, structure=None):
        """Loci of ``L(jw)`` before/after against ``-1/N(M)``; needs the plant and structure."""
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 5))
        if plant is not None and structure is not None:
            worst = self.before.prediction or self.after.prediction  # the element whose cycle is tuned
            cut = worst.element if worst is not None else None
            for label, g in (("before", self.initial_gains), ("after", self.gains)):
                a = predict_limit_cycles(plant, DelayedOutputController.from_dict(structure, g), cut=cut)
                a.plot(ax=ax)
                ax.lines[-2 - len(a)].set_label(f"L(jω) {label}")
            ax.legend()
        ax.set_title(f"Readjustment: predicted M1 {self.predicted_before:.3g} → {self.predicted_after:.3g}")
        return fig


def _constraints(m: LoopMetrics, rho_max, os_max, ts_max) -> dict[str, float]:
    """Scaled constraint values ``g <= 0``."""
    return {
        "spectral_radius": (m.spectral_radius - rho_max) / (1.0 - rho_max),
        "overshoot": (m.overshoot - os_max) / os_max,
        "settling_time": (min(m.settling_time, 10 * ts_max) - ts_max) / ts_max,
    }


def readjust_gains(
    plant,
    controller: DelayedOutputController,
    *,
    free: tuple[str, ...] | None = None,
    max_spectral_radius: float | None = None,
    overshoot_max: float = 0.20,
    settling_time_max: float = 5.0,
    settling_band: float = 0.02,
    n_restarts: int = 3,
    max_evaluations: int = 1500,
    simulate: bool = True,
    step_amplitude: float = 0.2,
    t_final: float = 90.0,
) -> TuningResult:
    """Minimise the predicted limit-cycle amplitude ``M1`` over the gains ``free``.

    Parameters
    ----------
    plant : plants.linear.LinearPlant
    controller : DelayedOutputController
        Initial gains and the structure (``T``, delays, integrators).
    free : tuple of str, optional
        Gains to vary; default the gain on ``y(k)`` and the integrator gains, which for Kim's structure
        are the three the paper readjusts (K1, K5, K6; Table 1's "K_s", "K_r"). Pass
        ``structure.gain_names`` for all.
    max_spectral_radius : float, optional
        Stability margin; default ``exp(-4T/Ts)`` (the slowest mode decays to 2 % within the
        settling time), as :func:`servosynth.synthesis.spectral_radius.default_max_spectral_radius`.
    overshoot_max, settling_time_max, settling_band : float
        Step requirements on the linear closed loop (fraction, s, fraction).
    n_restarts : int
        Nelder-Mead restarts from the best point with a fresh simplex (escapes simplex collapse).
    max_evaluations : int
        Evaluation budget per restart.
    simulate : bool
        Confirm with the sticking-friction simulation of a ``step_amplitude`` step over ``t_final``.

    Returns
    -------
    TuningResult
    """
    from servosynth.synthesis.spectral_radius import default_max_spectral_radius

    t_start = time.perf_counter()
    plant = as_plant(plant)
    s = controller.structure
    names = s.gain_names
    if free is None:
        free = (names[0], *names[len(names) - s.n_integrators :])
    unknown = [n for n in free if n not in names]
    if unknown:
        raise ValueError(f"no gain {unknown[0]!r} in this structure (gains: {', '.join(names)})")
    if not plant.friction:
        raise ValueError("the plant has no friction element, so there is no limit cycle to shrink")
    idx = [names.index(n) for n in free]
    if max_spectral_radius is None:
        rho_max, margin = default_max_spectral_radius(s.T, settling_time_max)
    else:
        rho_max, margin = float(max_spectral_radius), "given"
    Phi, Gamma = plant.discretize(s.T)
    loop = augment(Phi, Gamma, plant.C, s)
    K0 = controller.gains.copy()

    def metrics(x) -> LoopMetrics:
        K = K0.copy()
        K[idx] = x
        return evaluate_gains(
            plant,
            DelayedOutputController(s, K),
            settling_band=settling_band,
            horizon=6 * settling_time_max,
            loop=loop,
        )

    before = metrics(K0[idx])
    if before.M1 == 0.0:  # no stable intersection of L(jw) with -1/N(M): nothing to shrink
        g0 = _constraints(before, rho_max, overshoot_max, settling_time_max)
        broken = tuple(k for k, v in g0.items() if v > 0)
        if before.spectral_radius >= 1.0:
            # an unstable linear loop has no equilibrium to cycle about: "no limit cycle" is no answer
            rho = before.spectral_radius
            status = (
                f"the linear loop is unstable with these gains (spectral radius {rho:.4g} >= 1): "
                "no limit cycle to shrink; nothing tuned"
            )
        elif broken:
            status = (
                "no stable limit cycle is predicted at any friction element; gains left as they are, "
                f"but they fail {', '.join(broken)}"
            )
        else:
            status = "no stable limit cycle is predicted at any friction element; gains left as they are"
        return TuningResult(
            gains=before.gains,
            initial_gains=controller.gains_dict(),
            free=tuple(free),
            before=before,
            after=before,
            simulated_before=None,
            simulated_after=None,
            max_spectral_radius=rho_max,
            margin=margin,
            overshoot_max=overshoot_max,
            settling_time_max=settling_time_max,
            status=status,
            success=not broken and before.spectral_radius < 1.0,
            iterations=0,
            n_evaluations=1,
            restarts=0,
            active_constraints=(),  # nothing was optimised; the status names what the gains break
            wall_time_s=time.perf_counter() - t_start,
        )
    M1_ref = before.M1
    n_eval = 0

    def objective(x) -> float:
        nonlocal n_eval
        n_eval += 1
        m = metrics(x)
        if m.spectral_radius >= 1.0:
            return 1e3 * m.spectral_radius  # worse than any stable point
        g = _constraints(m, rho_max, overshoot_max, settling_time_max)
        return m.M1 / M1_ref + PENALTY * sum(max(0.0, v) for v in g.values())

    x = K0[idx].astype(float)
    f = objective(x)
    iterations, restarts, status = 0, 0, ""
    while restarts < n_restarts:
        restarts += 1
        step = np.maximum(0.2 * np.abs(x), 0.05)
        simplex = np.vstack([x, x + np.diag(step)])
        res = minimize(
            objective,
            x,
            method="Nelder-Mead",
            options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-6, "maxfev": max_evaluations},
        )
        iterations += res.nit
        status = res.message
        improved = f - res.fun
        if res.fun < f:
            x, f = res.x, res.fun
        if improved < 1e-3 * abs(f):
            break
    after = metrics(x)
    g = _constraints(after, rho_max, overshoot_max, settling_time_max)
    feasible = all(v <= 1e-6 for v in g.values())
    gains = after.gains
    sim_before = sim_after = None
    if simulate:
        sim_before = simulated_limit_cycle(plant, controller, step_amplitude=step_amplitude, t_final=t_final)
        sim_after = simulated_limit_cycle(
            plant, DelayedOutputController.from_dict(s, gains), step_amplitude=step_amplitude, t_final=t_final
        )
    return TuningResult(
        gains=gains,
        initial_gains=controller.gains_dict(),
        free=tuple(free),
        before=before,
        after=after,
        simulated_before=sim_before,
        simulated_after=sim_after,
        max_spectral_radius=rho_max,
        margin=margin,
        overshoot_max=overshoot_max,
        settling_time_max=settling_time_max,
        status=str(status) + ("" if feasible else "; constraints violated at the result"),
        success=feasible,
        iterations=int(iterations),
        n_evaluations=n_eval,
        restarts=restarts,
        active_constraints=tuple(k for k, v in g.items() if v > -0.01),
        wall_time_s=time.perf_counter() - t_start,
    )
