"""Requirement checks on simulated responses: step metrics, steady-state error, effort, stability,
and limit-cycle detection in the tail of a response.

All functions take plain arrays or a :class:`servosynth.verification.sampled.Solution` and return frozen
result objects with a ``.plot()``. Times are in seconds, amplitudes in output units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _crossing_time(t, e, level, i):
    """Linear interpolation of the time where ``e`` crosses ``level`` between samples i and i+1."""
    e0, e1 = e[i], e[i + 1]
    if e1 == e0:
        return float(t[i + 1])
    return float(t[i] + (level - e0) * (t[i + 1] - t[i]) / (e1 - e0))


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures. ``overshoot`` is a fraction of the step size ``r_final - y0``;
    ``settling_time`` is the time after which ``|y - r_final|`` stays within ``band`` times the
    step size (inf if it never does within the record); ``rise_time`` is 10 % to 90 %."""

    overshoot: float
    settling_time: float
    rise_time: float
    peak: float
    peak_time: float
    step_size: float
    band: float
    t: np.ndarray
    y: np.ndarray
    r_final: float

    @property
    def settled(self) -> bool:
        return bool(np.isfinite(self.settling_time))

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(self.t, self.y, label="y")
        y0 = self.r_final - self.step_size
        for s in (1 - self.band, 1 + self.band):
            ax.axhline(y0 + s * self.step_size, color="grey", ls=":", lw=0.8)
        ax.axhline(self.r_final, color="k", ls="--", lw=0.8, label="r final")
        if self.settled:
            ax.axvline(self.settling_time, color="C1", lw=0.8, label=f"settled {self.settling_time:.3g} s")
        ax.plot([self.peak_time], [self.peak], "v", label=f"overshoot {100 * self.overshoot:.1f} %")
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
        return fig


def step_metrics(t, y, r_final: float, band: float = 0.02, y0: float | None = None) -> StepMetrics:
    """Overshoot, settling time and rise time of a step response ``y(t)`` towards ``r_final``.

    Parameters
    ----------
    t, y : array
        Time (s) and response; ``y0`` defaults to ``y[0]``.
    r_final : float
        Final value of the reference.
    band : float
        Settling band as a fraction of the step size (0.02 = 2 %).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    y0 = float(y[0]) if y0 is None else float(y0)
    size = float(r_final) - y0
    if size == 0:
        raise ValueError("step size is zero")
    e = (y - y0) / size  # normalised: 0 -> 1
    if not np.all(np.isfinite(e)):  # a diverged run: unbounded overshoot, never settles
        ip = int(np.argmax(~np.isfinite(e)))
        return StepMetrics(
            np.inf, np.inf, np.nan, float(y[ip]), float(t[ip]), size, band, t, y, float(r_final)
        )
    ip = int(np.argmax(e))
    overshoot = max(0.0, float(e[ip]) - 1.0)
    out = np.flatnonzero(np.abs(e - 1.0) > band)
    if out.size == 0:
        settling = float(t[0])
    elif out[-1] == e.size - 1:
        settling = np.inf
    else:
        i = int(out[-1])
        lvl = 1.0 + band if e[i] > 1.0 else 1.0 - band
        settling = _crossing_time(t, e, lvl, i)
    rise = np.nan
    i10 = np.flatnonzero(e >= 0.1)
    i90 = np.flatnonzero(e >= 0.9)
    if i10.size and i90.size and i10[0] > 0 and i90[0] > 0:
        rise = _crossing_time(t, e, 0.9, i90[0] - 1) - _crossing_time(t, e, 0.1, i10[0] - 1)
    return StepMetrics(
        overshoot, settling, float(rise), float(y[ip]), float(t[ip]), size, band, t, y, float(r_final)
    )


@dataclass(frozen=True)
class SteadyStateError:
    """Tracking error ``r - y`` over the tail ``t >= t_start`` of a response (output units)."""

    final: float
    mean: float
    max_abs: float
    rms: float
    t_start: float
    t: np.ndarray
    e: np.ndarray

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot(self.t, self.e)
        ax.axvline(self.t_start, color="grey", ls=":")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("r - y")
        ax.set_title(f"tail: max |e| = {self.max_abs:.3g}, mean = {self.mean:.3g}")
        return fig


def steady_state_error(sol, tail: float = 0.2) -> SteadyStateError:
    """Error ``r - y`` on the last ``tail`` fraction of the run (on ``sol.t``)."""
    if not 0 < tail <= 1:
        raise ValueError("tail is a fraction of the run in (0, 1]")
    t, e = np.asarray(sol.t), np.asarray(sol.r) - np.asarray(sol.y)
    t_start = t[-1] - tail * (t[-1] - t[0])
    m = t >= t_start
    et = e[m]
    with np.errstate(over="ignore"):  # a diverged run has an infinite rms, which is the answer
        rms = float(np.sqrt(np.mean(et**2)))
    return SteadyStateError(
        float(e[-1]),
        float(et.mean()),
        float(np.max(np.abs(et))),
        rms,
        float(t_start),
        t,
        e,
    )


@dataclass(frozen=True)
class PeakEffort:
    """Largest ``|u|`` of the applied command and when it occurs."""

    value: float
    time: float
    t: np.ndarray
    u: np.ndarray

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3))
        ax.step(self.t, self.u, where="post")
        ax.plot([self.time], [self.u[np.argmax(np.abs(self.u))]], "o")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("u")
        return fig


def peak_effort(sol) -> PeakEffort:
    u = np.asarray(sol.u)
    i = int(np.argmax(np.abs(u)))
    return PeakEffort(float(abs(u[i])), float(sol.t[i]), np.asarray(sol.t), u)


@dataclass(frozen=True)
class SaturationTime:
    """Total time (s) the controller asks for ``|u| >= limit`` (each sample holds for ``T``)."""

    seconds: float
    fraction: float
    limit: float
    n_samples: int

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(4, 3))
        ax.bar(["saturated", "free"], [self.fraction, 1 - self.fraction])
        ax.set_title(f"|u| >= {self.limit:g}: {self.seconds:.3g} s")
        return fig


def saturation_time(sol, limit: float) -> SaturationTime:
    """Time spent at the limit, from the raw controller output ``sol.u_command`` at the samples."""
    u = np.asarray(getattr(sol, "u_command", sol.u))
    T = float(getattr(sol, "T", 0.0)) or float(np.diff(sol.sample_times[:2])[0])
    held = u[:-1]  # the last sample's command is never held
    n = int(np.sum(np.abs(held) >= limit * (1 - 1e-12)))
    return SaturationTime(n * T, n / max(held.size, 1), float(limit), n)


@dataclass(frozen=True)
class Stability:
    """``stable`` = all states finite, ``max |x| <= bound``, and the tracking-error envelope of
    the last quarter of the run at most ``(1 + growth_tol)`` times that of the third quarter
    (plus ``atol``). A sustained limit cycle is bounded, hence stable in this sense."""

    stable: bool
    finite: bool
    bounded: bool
    growth_ratio: float
    max_abs_state: float
    reason: str

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(4, 3))
        ax.bar(["growth ratio"], [self.growth_ratio])
        ax.axhline(1.0, color="k", ls=":")
        ax.set_title("stable" if self.stable else f"unstable: {self.reason}")
        return fig


def is_stable(sol, growth_tol: float = 0.05, bound: float = 1e6, atol: float = 1e-9) -> Stability:
    x = np.asarray(sol.x)
    e = np.asarray(sol.r) - np.asarray(sol.y)
    finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(e)))
    if not finite:
        return Stability(False, False, False, np.inf, np.inf, "non-finite state")
    mx = float(np.max(np.abs(x)))
    bounded = mx <= bound
    n = e.size
    q3 = np.max(np.abs(e[n // 2 : 3 * n // 4])) if n >= 4 else np.max(np.abs(e))
    q4 = np.max(np.abs(e[3 * n // 4 :])) if n >= 4 else np.max(np.abs(e))
    ratio = float(q4 / q3) if q3 > 0 else (0.0 if q4 <= atol else np.inf)
    growing = q4 > (1 + growth_tol) * q3 + atol
    reason = "" if bounded and not growing else ("state exceeds bound" if not bounded else "error grows")
    return Stability(bool(bounded and not growing), True, bool(bounded), ratio, mx, reason)


@dataclass(frozen=True)
class LimitCycle:
    """Sustained oscillation in the tail of a response.

    ``amplitude`` is half the peak-to-peak of the linearly detrended tail (output units);
    ``omega`` (rad/s) comes from the mean spacing of its zero crossings (two per period),
    ``omega_fft`` from the FFT peak, ``fundamental_amplitude`` from a least-squares sinusoid at
    ``omega``. ``present`` needs an amplitude above ``threshold`` (= ``rel_threshold`` times the
    peak-to-peak of the whole signal, at least ``abs_threshold``), at least three mid-level
    crossings (one period) in the tail, and a second half of the tail at least half as large as the first
    (a decaying transient is not a limit cycle).
    """

    present: bool
    amplitude: float
    omega: float
    omega_fft: float
    fundamental_amplitude: float
    n_crossings: int
    decay_ratio: float
    threshold: float
    tail_start: float
    t: np.ndarray
    y: np.ndarray

    @property
    def period(self) -> float:
        return 2 * np.pi / self.omega if self.omega > 0 else np.inf

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot(self.t, self.y)
        ax.axvspan(self.tail_start, self.t[-1], color="grey", alpha=0.15, label="tail")
        ax.set_xlabel("t (s)")
        txt = f"amplitude {self.amplitude:.3g}, omega {self.omega:.3g} rad/s" if self.present else "none"
        ax.set_title(f"limit cycle: {txt}")
        ax.legend(fontsize=8)
        return fig


def _mid_crossings(tt, d):
    """Interpolated times where ``d`` crosses its mid-level (max + min)/2."""
    c = d - 0.5 * (d.max() + d.min())
    nz = c != 0
    ts, cs = tt[nz], c[nz]
    i = np.flatnonzero(np.sign(cs[:-1]) != np.sign(cs[1:]))
    return ts[i] - cs[i] * (ts[i + 1] - ts[i]) / (cs[i + 1] - cs[i]) if i.size else ts[i]


def _omega(tc):
    return float(np.pi * (tc.size - 1) / (tc[-1] - tc[0])) if tc.size >= 2 else 0.0


def detect_limit_cycle(
    t, y, tail_fraction: float = 0.3, rel_threshold: float = 1e-3, abs_threshold: float = 1e-12
) -> LimitCycle:
    """Detect a sustained oscillation in the last ``tail_fraction`` of ``y(t)``.

    The trend (a ramp being tracked) is a straight line fitted jointly with a sinusoid at the
    crossing frequency, so a tail holding a non-integer number of periods is not tilted.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    t_start = t[-1] - tail_fraction * (t[-1] - t[0])
    m = t >= t_start
    tt, yt = t[m], y[m]
    if not np.all(np.isfinite(yt)):  # a diverged run: no cycle to fit (and no SVD of inf)
        return LimitCycle(False, np.inf, 0.0, 0.0, np.inf, 0, np.inf, np.inf, float(t_start), t, y)
    s = tt - tt[0]
    p = np.polyfit(s, yt, 1) if tt.size > 2 else np.array([0.0, yt.mean()])
    d = yt - np.polyval(p, s)
    omega = _omega(_mid_crossings(tt, d))
    fund = 0.0
    for _ in range(6):  # trend and crossing frequency refine each other
        if omega <= 0:
            break
        X = np.column_stack([np.ones_like(s), s, np.sin(omega * s), np.cos(omega * s)])
        c = np.linalg.lstsq(X, yt, rcond=None)[0]
        d = yt - c[0] - c[1] * s
        fund = float(np.hypot(c[2], c[3]))
        omega_new = _omega(_mid_crossings(tt, d))
        if abs(omega_new - omega) <= 1e-9 * omega:
            break
        omega = omega_new
    tc = _mid_crossings(tt, d)
    omega = _omega(tc)
    amp = 0.5 * float(d.max() - d.min())
    thr = max(rel_threshold * float(np.ptp(y)), abs_threshold)
    omega_fft = 0.0
    if tt.size >= 8:
        dt = float(np.median(np.diff(tt)))
        F = np.fft.rfft(d * np.hanning(d.size))
        k = int(np.argmax(np.abs(F[1:]))) + 1
        omega_fft = float(2 * np.pi * k / (d.size * dt))
    half = d.size // 2
    a1 = np.ptp(d[:half]) if half > 1 else 0.0
    a2 = np.ptp(d[half:]) if half > 1 else 0.0
    decay = float(a2 / a1) if a1 > 0 else 0.0
    present = bool(amp > thr and tc.size >= 3 and decay >= 0.5)
    return LimitCycle(present, amp, omega, omega_fft, fund, int(tc.size), decay, thr, float(t_start), t, y)


def _mid_crossings_rows(tt, D):
    """:func:`_mid_crossings` of every row of ``D``: (count, first, last) crossing times per row."""
    c = D - 0.5 * (D.max(axis=1) + D.min(axis=1))[:, None]
    pos = c > 0
    x = pos[:, :-1] != pos[:, 1:]
    count = x.sum(axis=1)
    n = c.shape[1]
    i0 = x.argmax(axis=1)
    i1 = n - 2 - x[:, ::-1].argmax(axis=1)
    rows = np.arange(c.shape[0])

    def at(i):
        ci, cj = c[rows, i], c[rows, i + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            return tt[i] - ci * (tt[i + 1] - tt[i]) / (cj - ci)

    first, last = at(i0), at(i1)
    for r in np.flatnonzero((c == 0).any(axis=1)):  # a sample exactly at the mid-level: the scalar rule
        tc = _mid_crossings(tt, D[r])
        count[r] = tc.size
        first[r], last[r] = (tc[0], tc[-1]) if tc.size else (0.0, 0.0)
    return count, first, last


def _omega_rows(count, first, last):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(count >= 2, np.pi * (count - 1) / (last - first), 0.0)


def detect_limit_cycles(
    t, Y, tail_fraction: float = 0.3, rel_threshold: float = 1e-3, abs_threshold: float = 1e-12
) -> list[LimitCycle]:
    """:func:`detect_limit_cycle` of many responses on one time grid at once (rows of ``Y``).

    The same steps for all rows together (the trend-and-sinusoid fits by normal equations instead of
    ``lstsq``): each result equals ``detect_limit_cycle(t, Y[i])`` to round-off, and ``omega`` to the
    ``1e-9`` relative tolerance at which the trend-and-frequency refinement stops. For Monte-Carlo
    batches, where the per-call cost of the one-response version dominates.
    """
    t = np.asarray(t, float)
    Y = np.atleast_2d(np.asarray(Y, float))
    R = Y.shape[0]
    t_start = t[-1] - tail_fraction * (t[-1] - t[0])
    m = t >= t_start
    tt, Yt = t[m], Y[:, m]
    s = tt - tt[0]
    if tt.size > 2:
        p = np.polyfit(s, Yt.T, 1)
        D = Yt - (p[0][:, None] * s + p[1][:, None])
    else:
        D = Yt - Yt.mean(axis=1, keepdims=True)
    omega = _omega_rows(*_mid_crossings_rows(tt, D))
    fund = np.zeros(R)
    act = np.flatnonzero(omega > 0)
    for _ in range(6):  # trend and crossing frequency refine each other
        if not act.size:
            break
        w = omega[act, None] * s
        X = np.stack([np.ones_like(w), np.broadcast_to(s, w.shape), np.sin(w), np.cos(w)], axis=2)
        y = Yt[act]
        c = np.linalg.solve(X.transpose(0, 2, 1) @ X, np.einsum("rki,rk->ri", X, y)[:, :, None])[:, :, 0]
        D[act] = y - c[:, :1] - c[:, 1:2] * s
        fund[act] = np.hypot(c[:, 2], c[:, 3])
        omega_new = _omega_rows(*_mid_crossings_rows(tt, D[act]))
        done = np.abs(omega_new - omega[act]) <= 1e-9 * omega[act]
        omega[act[~done]] = omega_new[~done]
        act = act[~done & (omega_new > 0)]
    count, first, last = _mid_crossings_rows(tt, D)
    omega = _omega_rows(count, first, last)
    amp = 0.5 * (D.max(axis=1) - D.min(axis=1))
    thr = np.maximum(rel_threshold * np.ptp(Y, axis=1), abs_threshold)
    omega_fft = np.zeros(R)
    if tt.size >= 8:
        dt = float(np.median(np.diff(tt)))
        F = np.fft.rfft(D * np.hanning(D.shape[1]), axis=1)
        k = np.argmax(np.abs(F[:, 1:]), axis=1) + 1
        omega_fft = 2 * np.pi * k / (D.shape[1] * dt)
    half = D.shape[1] // 2
    a1 = np.ptp(D[:, :half], axis=1) if half > 1 else np.zeros(R)
    a2 = np.ptp(D[:, half:], axis=1) if half > 1 else np.zeros(R)
    with np.errstate(divide="ignore", invalid="ignore"):
        decay = np.where(a1 > 0, a2 / a1, 0.0)
    present = (amp > thr) & (count >= 3) & (decay >= 0.5)
    return [
        LimitCycle(
            bool(present[r]),
            float(amp[r]),
            float(omega[r]),
            float(omega_fft[r]),
            float(fund[r]),
            int(count[r]),
            float(decay[r]),
            float(thr[r]),
            float(t_start),
            t,
            Y[r],
        )
        for r in range(R)
    ]
