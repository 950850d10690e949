"""Limit cycles of the hybrid loop cut at a friction element: ``L(jw)``, ``1 + N L = 0``, Loeb, gains.

The linear part ``L(jw)`` of the loop (corrected eq (12)) from the plant's state-space model, the
predicted limit cycles where it meets ``-1/N(M)`` of the Coulomb element
(:mod:`.elements`), their stability by Loeb's criterion, and their exact gain derivatives by the
implicit function theorem.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import root

from servosynth.plants.linear import as_plant
from servosynth.synthesis.describing_function.elements import coulomb_df_locus, coulomb_df_of_lambda


def friction_element(plant, cut: str | None = None):
    """The friction element the loop is cut at: by name (``"motor"``; ``"motor_friction"`` also
    accepted), or the plant's only element when ``cut`` is None."""
    names = [fe.name for fe in plant.friction]
    if cut is None:
        if len(names) == 1:
            return plant.friction[0]
        raise ValueError(
            f"plant {plant.name!r} has {len(names)} friction elements; name the one to cut at "
            f"(has: {', '.join(names) or 'none'})"
        )
    name = cut.removesuffix("_friction") if cut not in names else cut
    for fe in plant.friction:
        if fe.name == name:
            return fe
    raise ValueError(
        f"plant {plant.name!r} has no friction element {cut!r} (has: {', '.join(names) or 'none'})"
    )


def _plant_parts(plant, omega, cut, T):
    """Frequency responses of the plant cut at the friction element, independent of the gains:
    ``(gu, gf, au, af, Ev, zoh_over_T)`` with ``y = gu u + gf tau_s`` and
    ``tau_a = (af tau_s + au u)/Ev`` (arrays over ``omega``)."""
    fe = friction_element(plant, cut)
    A, B, C = plant.A, plant.B[:, 0], plant.C[0]
    e = np.asarray(fe.column, float)
    v = fe.velocity_index
    Ev = e[v]
    if Ev == 0.0:
        raise ValueError(f"friction column of {fe.name!r} does not act on its velocity state")
    # Cut at the element: the applied torque is tau_a = (A_v x + B_v u)/E_v and the friction state
    # integrates tau_s = tau_a + f; so with tau_s as the input, x' = A' x + B' u + e tau_s.
    Ap = A - np.outer(e, A[v]) / Ev
    Bp = B - e * B[v] / Ev
    w = np.atleast_1d(np.asarray(omega, float))
    s = 1j * w
    n = A.shape[0]
    resolvent = s[:, None, None] * np.eye(n) - Ap
    X = np.linalg.solve(resolvent, np.broadcast_to(np.stack([Bp, e], axis=1), (w.size, n, 2)))
    Xu, Xf = X[..., 0], X[..., 1]  # state per unit u and per unit tau_s
    zoh_over_T = (1.0 - np.exp(-s * T)) / (s * T)  # ZOH with the sampler's 1/T (fundamental only)
    return Xu @ C, Xf @ C, Xu @ A[v] + B[v], Xf @ A[v], Ev, zoh_over_T


_SCAN_PARTS: dict = {}  # (id(plant), cut, T, grid) -> (plant, parts): the scan grid is fixed


def _scan_parts(plant, w, cut, T):
    """:func:`_plant_parts` on a scan grid, kept per plant object: a design evaluates the same
    plant's grid at every iterate, and only the controller changes."""
    key = (id(plant), cut, T, w.size, w[0], w[-1])
    hit = _SCAN_PARTS.get(key)
    if hit is None or hit[0] is not plant:
        if len(_SCAN_PARTS) > 32:
            _SCAN_PARTS.clear()
        hit = _SCAN_PARTS[key] = (plant, _plant_parts(plant, w, cut, T))
    return hit[1]


def _loop_responses(plant, controller, omega, cut, parts=None):
    """``(L, Y/tau_s)`` at ``omega``: negated applied torque and output per accelerating torque."""
    T = controller.T
    gu, gf, au, af, Ev, zoh = parts if parts is not None else _plant_parts(plant, omega, cut, T)
    w = np.atleast_1d(np.asarray(omega, float))
    HD = zoh * controller.transfer(np.exp(1j * w * T))
    Y = gf / (1.0 + HD * gu)
    U = -HD * Y
    tau_a = (af + au * U) / Ev
    return -tau_a, Y


def linear_part(plant, controller, omega, *, cut: str | None = None):
    """Linear part ``L(jw)`` of the hybrid loop seen by the friction element (corrected eq (12)).

    The loop is cut at the friction element ``cut`` (the name of a
    :class:`servosynth.plants.linear.FrictionElement`; None: the plant's only one): input
    ``tau_s`` (N·m, the torque that accelerates the friction state), output ``-tau_a`` (the
    applied torque, sign flipped so that the limit-cycle condition is ``1 + N L = 0``). Inside:
    the plant from its state-space matrices (so any :class:`servosynth.plants.linear.LinearPlant`
    works; other friction elements are left out, as the paper drops the load friction), the output
    sampler as ``1/T``, the ZOH ``(1 - e^{-sT})/s`` and the
    exact ``D(e^{jwT})`` with ``u = -D(z) y``. For the Kim joint this is

        L = Kt Kb/(R Jm s) + Ks J/(n^2 Jm (J s^2 + Ks))
            + (Ka Kt/R) (1 - e^{-sT})/(sT) D(e^{sT}) Kp Ks/(n Jm s^2 (J s^2 + Ks)).

    Parameters
    ----------
    plant : plants.linear.LinearPlant
    controller : object with ``.T`` (s) and ``.transfer(z)``
        E.g. :class:`servosynth.synthesis.delayed_output.DelayedOutputController`.
    omega : float or array_like
        Frequencies, rad/s (meaningful below the Nyquist frequency ``pi/T``).
    cut : str, optional
        Which friction element to cut at (its name); None for the plant's only element.

    Returns
    -------
    ndarray of complex
    """
    return _loop_responses(as_plant(plant), controller, omega, cut)[0]


@dataclass(frozen=True)
class LimitCyclePrediction:
    """One intersection of ``L(jw)`` with ``-1/N(M)``.

    Attributes
    ----------
    omega : float
        Frequency, rad/s.
    M : float
        Applied-torque amplitude at the friction element, N·m.
    M_volts : float
        ``M R/Kt`` (the paper's Table 1 unit), V; NaN if the plant does not carry ``R``, ``Kt``.
    M1 : float
        Output (``x1``) amplitude, output units (V for the Kim joint).
    stable : bool
        Loeb's criterion: a small rise of ``M`` moves the roots of ``1 + N(M) L(s)`` into the left
        half plane (the oscillation returns to this amplitude; an observable limit cycle).
    lam : float
        ``F/M``.
    N : complex
        Describing-function value.
    residual : float
        ``|1 + N L|`` at the solution.
    element : str
        The friction element the loop was cut at.
    """

    omega: float
    M: float
    M_volts: float
    M1: float
    stable: bool
    lam: float
    N: complex
    residual: float
    element: str = ""

    def as_dict(self) -> dict:
        keys = ("omega", "M", "M_volts", "M1", "stable", "element")
        return {k: getattr(self, k) for k in keys}


@dataclass(frozen=True)
class LimitCycleAnalysis:
    """Predicted limit cycles (iterable like a list of :class:`LimitCyclePrediction`) and the loci."""

    predictions: tuple[LimitCyclePrediction, ...]
    omega: np.ndarray = field(repr=False)
    L: np.ndarray = field(repr=False)
    friction_level: float = 0.0
    volts_per_Nm: float = float("nan")
    cut: str = ""

    def __iter__(self):
        return iter(self.predictions)

    def __len__(self):
        return len(self.predictions)

    def __getitem__(self, i):
        return self.predictions[i]

    @property
    def stable(self) -> tuple[LimitCyclePrediction, ...]:
        return tuple(p for p in self.predictions if p.stable)

    @property
    def worst_M1(self) -> float:
        """Largest output amplitude among stable predicted limit cycles (0 if none)."""
        return max((p.M1 for p in self.stable), default=0.0)

    def plot(self, ax=None, *, zoom: bool = True):
        """Loci of ``L(jw)`` and ``-1/N(M)`` with the intersections (the paper's Fig. 8)."""
        import matplotlib.pyplot as plt

        fig = ax.figure if ax is not None else plt.figure(figsize=(6, 5))
        ax = ax or fig.add_subplot()
        lam, phase, logr = coulomb_df_locus()
        ninv = np.exp(logr + 1j * phase)
        ax.plot(self.L.real, self.L.imag, label="L(jω)")
        ax.plot(ninv.real, ninv.imag, "--", label="−1/N(M)")
        for p in self.predictions:
            z = -1.0 / p.N
            ax.plot(z.real, z.imag, "o" if p.stable else "x", color="k")
            amp = f"M={p.M_volts:.3f} V" if np.isfinite(p.M_volts) else f"M={p.M:.3g} N·m"
            ax.annotate(f"ω={p.omega:.2f}, {amp}\nM1={p.M1:.3g}", (z.real, z.imag), fontsize=8)
        if zoom:  # on the intersections, or on the -1/N locus (|L| is huge at low frequency)
            r = 2.0 * np.max(np.abs([-1.0 / p.N for p in self.predictions])) if self.predictions else 3.0
            ax.set_xlim(-r, r / 2)
            ax.set_ylim(-r / 2, r)
        ax.axhline(0, color="0.7", lw=0.5)
        ax.axvline(0, color="0.7", lw=0.5)
        ax.set_xlabel("Re")
        ax.set_ylabel("Im")
        ax.set_title(f"Describing-function loci, loop cut at the {self.cut} friction")
        ax.legend()
        return fig


def _volts_per_Nm(plant) -> float:
    p = (plant.meta or {}).get("parameters", {})
    return p["R"] / p["Kt"] if "R" in p and "Kt" in p else float("nan")


def predict_limit_cycles(
    plant,
    controller,
    *,
    omega_range: tuple[float, float] | None = None,
    n_omega: int = 1500,
    cut: str | None = None,
) -> LimitCycleAnalysis:
    """Solve ``1 + N(M) L(jw) = 0`` for the friction element ``cut``.

    A log-spaced scan of ``w`` compares ``|L|`` with the radius of the ``-1/N`` locus at the same
    phase (the locus is single-valued in phase, from ``-1`` at ``M -> inf`` to ``+j inf`` at
    ``M -> F``); each sign change is refined by a 2-D root solve in ``(w, log M)``.

    Parameters
    ----------
    plant, controller, cut
        As :func:`linear_part`.
    omega_range : (float, float), optional
        Scan range, rad/s; default ``(1e-2, 0.999 pi/T)``.
    n_omega : int
        Scan points.

    Returns
    -------
    LimitCycleAnalysis
    """
    plant = as_plant(plant)
    fe = friction_element(plant, cut)
    cut = fe.name
    F = fe.level
    T = controller.T
    lo, hi = omega_range or (1e-2, 0.999 * np.pi / T)
    w = np.geomspace(lo, hi, n_omega)
    L = _loop_responses(plant, controller, w, cut, _scan_parts(plant, w, cut, T))[0]
    lam_tab, ph_tab, logr_tab = coulomb_df_locus()
    ph = np.angle(L)
    inside = (ph > ph_tab.min()) & (ph < ph_tab.max())
    g = np.log(np.abs(L)) - np.interp(ph, ph_tab[::-1], logr_tab[::-1])
    lam_guess = np.interp(ph, ph_tab[::-1], lam_tab[::-1])
    vpn = _volts_per_Nm(plant)
    if F <= 0.0:  # no Coulomb force: N(M) = 0, the -1/N locus is at infinity, nothing to intersect
        return LimitCycleAnalysis((), w, L, F, vpn, cut)

    def residual(x):
        ww, lnM = x
        N = coulomb_df_of_lambda(F / np.exp(lnM))
        r = 1.0 + N * linear_part(plant, controller, ww, cut=cut)[0]
        return [r.real, r.imag]

    preds = []
    for i in np.flatnonzero(inside[:-1] & inside[1:] & (np.sign(g[:-1]) != np.sign(g[1:]))):
        if abs(g[i] - g[i + 1]) > 1.0:
            continue  # jump across a pole of L, not a crossing
        t = g[i] / (g[i] - g[i + 1])
        w0 = w[i] * (w[i + 1] / w[i]) ** t
        lam0 = lam_guess[i] + t * (lam_guess[i + 1] - lam_guess[i])
        sol = root(residual, [w0, np.log(F / lam0)], method="hybr", options={"xtol": 1e-13})
        ww, lnM = sol.x
        M = float(np.exp(lnM))
        lam = F / M
        converged = sol.success or np.hypot(*residual(sol.x)) < ROOT_TOLERANCE
        if not (converged and 0 < lam < 1 and lo <= ww <= hi):
            continue
        preds.append(_prediction(plant, controller, cut, float(ww), M, F, vpn))
    return LimitCycleAnalysis(tuple(preds), w, L, F, vpn, cut)


# |1 + N(M) L(jw)| at which a root is accepted although hybr reports "no progress": near the end of
# the friction curve (M -> F, where N' is singular) it stalls at 1e-10 to 1e-9; a residual of 1e-8
# moves w and M by about as much relative, far below the describing function's own error.
ROOT_TOLERANCE = 1e-8


def refine_limit_cycle(
    plant, controller, near: LimitCyclePrediction, *, cut: str | None = None
) -> LimitCyclePrediction | None:
    """The intersection nearest ``near`` for a (slightly) different controller: the 2-D root solve
    of :func:`predict_limit_cycles` started at ``near`` instead of a scan (None if it fails).
    ``cut`` defaults to the element ``near`` was found at."""
    fe = friction_element(plant, cut or near.element or None)
    F, cut = fe.level, fe.name

    def residual(x):
        N = coulomb_df_of_lambda(F / np.exp(x[1]))
        r = 1.0 + N * linear_part(plant, controller, x[0], cut=cut)[0]
        return [r.real, r.imag]

    sol = root(residual, [near.omega, np.log(near.M)], method="hybr", options={"xtol": 1e-13})
    w, M = float(sol.x[0]), float(np.exp(sol.x[1]))
    converged = sol.success or np.hypot(*residual(sol.x)) < ROOT_TOLERANCE
    if not (converged and 0 < F / M < 1 and 0 < w < np.pi / controller.T):
        return None
    return _prediction(plant, controller, cut, w, M, F, _volts_per_Nm(plant))


def _prediction(plant, controller, cut, w, M, F, vpn) -> LimitCyclePrediction:
    N = coulomb_df_of_lambda(F / M)
    Lw, Y = (a[0] for a in _loop_responses(plant, controller, w, cut))
    # Loeb: ds/dM = N'/(N^2 L'(s)) with L'(s) = -j dL/dw; stable if it points into Re s < 0.
    dw = 1e-6 * w
    L_pm = linear_part(plant, controller, [w + dw, w - dw], cut=cut)
    dL_dw = (L_pm[0] - L_pm[1]) / (2 * dw)
    dM = 1e-7 * M
    dN_dM = (coulomb_df_of_lambda(F / (M + dM)) - coulomb_df_of_lambda(F / (M - dM))) / (2 * dM)
    ds_dM = dN_dM / (N**2 * (-1j * dL_dw))
    return LimitCyclePrediction(
        omega=w,
        M=M,
        M_volts=M * vpn,
        M1=float(abs(Y) * abs(N) * M),
        stable=bool(ds_dM.real < 0),
        lam=F / M,
        N=N,
        residual=float(abs(1 + N * Lw)),
        element=cut,
    )


@dataclass(frozen=True)
class LimitCycleSensitivity:
    """Derivatives of one predicted limit cycle with respect to the controller gains.

    Attributes
    ----------
    dM1_dK, domega_dK, dlnM_dK : ndarray, shape (p,)
        Of the output amplitude (output units per gain unit), the frequency (rad/s) and
        ``log M``.
    """

    dM1_dK: np.ndarray
    domega_dK: np.ndarray
    dlnM_dK: np.ndarray


def limit_cycle_sensitivity(
    plant, controller, prediction: LimitCyclePrediction, *, cut: str | None = None
) -> LimitCycleSensitivity:
    """Exact gain derivatives of a prediction by the implicit function theorem.

    The intersection ``r(w, ln M; K) = 1 + N(M) L(jw; K) = 0`` defines ``(w, ln M)`` as smooth
    functions of the gains while it stays transversal. ``L`` and the output response ``Y`` depend
    on the gains only through ``H D = (1 - e^{-sT})/(sT) D(e^{sT})``, which is linear in them
    (``controller.structure`` gives the basis, one gain at a time), and ``dL/dHD``, ``dY/dHD`` are
    closed-form. The partial derivatives in ``w`` and ``M`` (smooth, the gains fixed) are central
    differences of the exact responses. Then ``d(w, ln M)/dK = -r_x^{-1} r_K`` and
    ``M1 = |Y| |N| M`` follows.

    Parameters
    ----------
    plant, controller, cut
        As :func:`predict_limit_cycles`; ``controller`` must have ``structure`` and ``gains``
        (:class:`servosynth.synthesis.delayed_output.DelayedOutputController`).
    prediction : LimitCyclePrediction
        From :func:`predict_limit_cycles` for the same plant and controller (``cut`` defaults to the
        element it was found at).
    """
    fe = friction_element(plant, cut or prediction.element or None)
    F, cut = fe.level, fe.name
    return sensitivity_at(plant, controller, prediction.omega, prediction.M, F, cut)[1]


def sensitivity_at(plant, controller, w, M, F, cut) -> tuple[float, LimitCycleSensitivity]:
    """``(M1, sensitivity)`` of the cycle at frequency ``w`` (rad/s) and applied-torque amplitude ``M``
    (N·m) against the friction level ``F`` (N·m) of the element ``cut``: on an intersection of
    :func:`predict_limit_cycles`, or next to one (a difference quotient of the gradient)."""
    from servosynth.synthesis.delayed_output import DelayedOutputController

    T = controller.T
    p = controller.gains.size
    z = np.exp(1j * w * T)
    basis = np.array(
        [DelayedOutputController(controller.structure, np.eye(p)[i]).transfer(z) for i in range(p)]
    )
    gu, gf, au, af, Ev, zoh = (np.ravel(a)[0] if np.ndim(a) else a for a in _plant_parts(plant, w, cut, T))
    HD = zoh * controller.transfer(z)
    den = 1.0 + HD * gu
    Y = gf / den
    L = -(af - au * HD * Y) / Ev
    phi = zoh * basis  # dHD/dK
    dL_dK = (au * Y / (Ev * den)) * phi
    dY_dK = (-Y * gu / den) * phi
    N = coulomb_df_of_lambda(F / M)
    hw = 1e-6 * w
    Lp, Yp = _loop_responses(plant, controller, [w + hw, w - hw], cut)
    dL_dw, dY_dw = (Lp[0] - Lp[1]) / (2 * hw), (Yp[0] - Yp[1]) / (2 * hw)
    hl = 1e-6
    dN_dl = (coulomb_df_of_lambda(F / (M * np.exp(hl))) - coulomb_df_of_lambda(F / (M * np.exp(-hl)))) / (
        2 * hl
    )
    rx = np.array([N * dL_dw, dN_dl * L])  # dr/d(w, ln M)
    Jx = np.array([[rx[0].real, rx[1].real], [rx[0].imag, rx[1].imag]])
    rK = N * dL_dK
    JK = np.vstack([rK.real, rK.imag])
    dx = -np.linalg.solve(Jx, JK)  # (2, p)
    dlnM1 = (dY_dK / Y).real + (dY_dw / Y).real * dx[0] + ((dN_dl / N).real + 1.0) * dx[1]
    M1 = float(abs(Y) * abs(N) * M)
    return M1, LimitCycleSensitivity(M1 * dlnM1, dx[0], dx[1])
