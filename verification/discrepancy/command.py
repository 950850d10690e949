"""The loop split at the logged command: what the logged ``u`` says about the command path, and the
controller replayed from the logged ``y`` and ``r`` against it.

A bench logs the command where it leaves the controller (after the DAC, before the amplifier). The
command is held over each sample; it changes at ``kT + delay``. From a log finer than the sample time
the change instants give the delay directly: every change lies between two time stamps, and the
phase ``delay`` (modulo ``T``) is where those intervals overlap (the record's ``t = 0`` is taken as
a sample instant, as when the controller triggers the recorder). Each interval is widened by the
time stamps' rounding (a CSV written to 7 significant digits stamps a row taken just before ``kT``
as ``kT`` itself), so a change at the sample instant reads as phase 0, not as a phase a rounding
error short of ``T``. The value held over sample ``k``
is the median of the logged values strictly inside ``(kT + delay, (k+1)T + delay)``.

Controller replay: the controller run on the logged ``y`` (local mean over a quarter sample either
side of ``kT``) and ``r``; its command and the logged one are compared after ``m`` differences
(``m`` = the controller's integrators), which removes the integrators' unknown initial state and
the random walk that recorder noise drives in them. The differences are taken over every ``W``-th
sample: the replayed command carries the controller's response to the record's own noise at the
samples, and where that dominates its sample-to-sample differences (high gains on a fine encoder:
0.027 V of noise against 0.013 V of signal) a least-squares gain is diluted towards 0 (it read
-0.05 for the gains that ran). ``W`` is the shortest stride (1, 2, 4, ...) at which that response,
simulated, is at most 1 % of the replayed differences' power; what remains of the dilution is
divided out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CommandLog:
    """The logged command as the plant replay uses it.

    ``held[k]`` is the command held over sample ``k`` (input units). ``delay`` is the measured
    phase of the changes after the sample instants (s) and ``delay_interval`` the range every
    observed change allows; both None when the log is not finer than the sample time or shows no
    consistent phase. ``n_changes`` counts the changes seen, ``coverage`` the fraction of them
    consistent with ``delay``.
    """

    held: np.ndarray
    delay: float | None
    delay_interval: tuple[float, float] | None
    n_changes: int
    coverage: float
    fine: bool
    spread: float  # RMS of the logged values around the held value (u recorder noise), input units
    resolution: float = 0.0  # step of the logged values' lattice (recorder quantum), input units
    per_sample: float = 1.0  # logged rows per held value
    stamp_error: float = 0.0  # bound on a time stamp's rounding error, s

    @property
    def held_error(self) -> float:
        """Standard deviation of a held value's error: the recorder step (uniform) and its noise."""
        return float(np.sqrt(self.resolution**2 / 12 + 1.57 * self.spread**2 / max(self.per_sample, 1.0)))

    def as_dict(self) -> dict:
        return {
            "delay_s": self.delay,
            "delay_interval_s": list(self.delay_interval) if self.delay_interval else None,
            "n_changes": self.n_changes,
            "coverage": self.coverage,
            "log_finer_than_sample": self.fine,
            "spread": self.spread,
            "resolution": self.resolution,
            "held_error": self.held_error,
            "stamp_error_s": self.stamp_error,
        }


def command_log(t: np.ndarray, u: np.ndarray, T: float, K: int, stamp_error: float = 0.0) -> CommandLog:
    """Held values and change phase of the logged command ``u(t)`` for samples ``0..K``.

    ``stamp_error`` bounds the rounding error of a time stamp (s), see :func:`stamp_error`.
    """
    t = np.asarray(t, float)
    u = np.asarray(u, float)
    dt = float(np.median(np.diff(t)))
    if dt > T / 3:  # one row per sample (or coarser): the change instants are not observable
        held = u[np.clip(np.searchsorted(t, np.arange(K + 1) * T + 0.5 * dt, side="right") - 1, 0, None)]
        return CommandLog(held, None, None, 0, 0.0, False, 0.0, lattice_step(held))
    du = np.diff(u)
    noise = 1.4826 * float(np.median(np.abs(du))) / np.sqrt(2.0)
    thr = max(5.0 * noise, 1e-12 * (np.abs(u).max() + 1e-300))
    ch = np.flatnonzero(np.abs(du) > thr)
    delay = interval = None
    coverage = 0.0
    if ch.size >= 3:
        # the change happened in (t_i, t_{i+1}] (each end known to the stamps' rounding): that, modulo
        # T, plus the floating-point rounding of the modulo itself
        e = stamp_error + 4 * float(np.spacing(np.abs(t).max() + T))
        a = np.mod(t[ch] - e, T)
        w = t[ch + 1] - t[ch] + 2 * e
        ok = w < T
        a, w = a[ok], w[ok]
        # sweep the circle [0, T) for the phase covered by the most intervals (a, a + w]
        ev = np.concatenate([a, a + w, a + T, a + w + T])
        kind = np.concatenate([np.ones(a.size), -np.ones(a.size), np.ones(a.size), -np.ones(a.size)])
        order = np.lexsort((kind, ev))  # at equal times close before open: (a, b] intervals
        ev, kind = ev[order], kind[order]
        cov = np.cumsum(kind)
        j = int(np.argmax(cov))
        best = cov[j]
        lo, hi = ev[j], ev[j + 1] if j + 1 < ev.size else ev[j]
        coverage = float(best / max(a.size, 1))
        if coverage >= 0.9:
            lo = float(np.mod(lo, T))
            hi = lo + float(hi - ev[j])
            if 0.5 * (lo + hi) > T - (hi - lo) or hi > T:  # the changes straddle the sample instant: phase 0
                lo, hi = lo - T, hi - T
            interval = (max(lo, 0.0), max(hi, 0.0))
            delay = 0.5 * (interval[0] + interval[1])
    ph = delay if delay is not None else 0.0
    lo_ph, hi_ph = interval if interval else (0.0, 0.0)
    held = np.empty(K + 1)
    idx = np.searchsorted(t, np.arange(K + 2) * T + ph)
    spread = []
    for k in range(K + 1):
        inside = (t > k * T + hi_ph) & (t < (k + 1) * T + lo_ph)
        v = u[inside] if inside.any() else u[min(idx[k], u.size - 1) : min(idx[k + 1], u.size) or None]
        if v.size == 0:
            v = u[[min(idx[k], u.size - 1)]]
        held[k] = float(np.median(v))
        spread.append(v - held[k])
    s = np.concatenate(spread)
    return CommandLog(
        held,
        delay,
        interval,
        int(ch.size),
        coverage,
        True,
        float(np.sqrt(np.mean(s**2))),
        lattice_step(u),
        s.size / (K + 1),
        stamp_error,
    )


def stamp_error(t: np.ndarray) -> float:
    """Bound on the rounding error of the time stamps ``t`` as written (s).

    Half a unit in the last significant digit the stamps carry: the fewest significant digits that
    reproduce every stamp (a CSV written with ``%.7g`` carries 7: 0.5 us at 1 to 10 s). Stamps at full
    double precision give a bound of a few units in the last place.
    """
    e = written_error(t)
    return float(e.max()) if e.size else 0.0


def written_error(x: np.ndarray) -> np.ndarray:
    """Bound on each value's rounding error when ``x`` was written with a fixed number of significant
    digits (the fewest that reproduce every nonzero value): half a unit in its last digit; 0 at 0."""
    x = np.asarray(x, float)
    a = np.abs(np.where(np.isfinite(x), x, 0.0))
    nz = a > 0
    out = np.zeros(a.shape)
    if not nz.any():
        return out
    e10 = np.floor(np.log10(a[nz]))
    digits = np.full(e10.size, 17)
    for d in range(16, 0, -1):  # the fewest digits reproducing each value
        m = 10.0 ** (d - 1 - e10)
        same = np.abs(np.round(a[nz] * m) / m - a[nz]) <= 2 * np.spacing(a[nz])
        digits[same] = d
    out[nz] = 0.5 * 10.0 ** (e10 - digits.max() + 1)
    return out


def lattice_step(u: np.ndarray) -> float:
    """The step of the grid the logged values lie on (a recorder's or DAC's quantum), 0 when none.

    The smallest gap between distinct logged values, refined by least squares on the values' grid
    indices (small values first, where an index is unambiguous), accepted when (almost) every value
    is an integer multiple of it. A log written with a few significant digits shifts its large values
    off the grid by their rounding, so the smallest gap alone is off by that (20/65536 V written to 7
    digits: gaps of 3.050e-4 between values near 1 V, and no value a multiple of it).
    """
    v = np.unique(np.asarray(u, float))
    if v.size < 3:
        return 0.0
    gaps = np.diff(v)
    q = float(np.min(gaps))
    scale = float(np.max(np.abs(v)))
    if q <= 1e-9 * scale:
        return 0.0
    reach = 10.0
    while True:  # an index error of q's relative error times the index stays far below 1/2
        near = v[np.abs(v) <= reach * q]
        n = np.round(near / q)
        if n @ n > 0:
            q = float(n @ near / (n @ n))
        if reach * q >= scale:
            break
        reach *= 10.0
    # only values written finer than the step show it
    err = written_error(v)
    seen = err <= 0.1 * q
    if np.mean(seen) < 0.5:
        return 0.0
    frac = np.abs(v[seen] / q - np.round(v[seen] / q))
    return q if np.mean(frac < 1e-3 + (1e-9 * scale + err[seen]) / q) >= 0.95 else 0.0


def sampled(t: np.ndarray, y: np.ndarray, T: float, K: int) -> np.ndarray:
    """The logged ``y`` at the sample instants: mean of the rows within a quarter sample of ``kT``
    (a local straight-line fit when there are several), else linear interpolation."""
    ts = np.arange(K + 1) * T
    out = np.interp(ts, t, y)
    lo = np.searchsorted(t, ts - 0.25 * T)
    hi = np.searchsorted(t, ts + 0.25 * T, side="right")
    for k in np.flatnonzero(hi - lo >= 3):
        tt, yy = t[lo[k] : hi[k]] - ts[k], y[lo[k] : hi[k]]
        out[k] = float(np.polyfit(tt, yy, 1)[1])
    return out


@dataclass(frozen=True)
class ControllerReplay:
    """The spec's controller replayed on the logged ``y`` and ``r``, against the logged command.

    ``rms`` is the RMS of ``diff^m(u_logged - u_replayed)`` over every ``stride``-th sample (input
    units), ``rms_signal`` that of ``diff^m u_logged``; ``gain`` the least-squares factor from the
    replayed to the logged differences (its dilution by the replayed command's own noise divided
    out) and ``gain_sd`` its standard error. ``consistent`` when the gain is within 10 % of 1 or not
    significantly different from it.
    """

    m: int
    rms: float
    rms_signal: float
    gain: float
    gain_sd: float
    consistent: bool
    stride: int = 1

    def as_dict(self) -> dict:
        return {
            "differences": self.m,
            "rms": self.rms,
            "rms_signal": self.rms_signal,
            "gain": self.gain,
            "gain_sd": self.gain_sd,
            "consistent": self.consistent,
            "stride_samples": self.stride,
        }


def controller_replay(
    controller, y_s: np.ndarray, r_s: np.ndarray, held: np.ndarray, y_error: np.ndarray | None = None
) -> ControllerReplay:
    """Replay ``controller`` on samples ``y_s``, ``r_s`` and compare with the held command.

    ``y_error``: a draw of the error of ``y_s`` (the record's noise through :func:`sampled`), from
    which the replayed command's own noise is simulated; None takes ``y_s`` as exact.
    """
    state = controller.initial_state(float(y_s[0]))
    uh = np.empty(y_s.size)
    for k in range(y_s.size):
        uh[k], state = controller.step(state, float(y_s[k]), float(r_s[k]))
    m = int(getattr(getattr(controller, "structure", None), "n_integrators", 1))
    un = noise_response(controller, y_error) if y_error is not None else np.zeros(uh.size)
    W = 1
    while True:
        a, b, bn = (np.diff(x[::W], m) for x in (held, uh, un))
        bb, nn = float(b @ b), float(bn @ bn)
        if nn <= 0.01 * bb or (y_s.size // (2 * W)) < 80:  # keep 80 differences at least
            break
        W *= 2
    lam = max(1.0 - nn / bb, 0.01) if bb > 0 else 1.0  # the regression dilution by the noise in b
    g = float(a @ b) / bb / lam if bb > 0 else 1.0
    e = a - g * b
    sd = float(np.sqrt((e @ e) / max(a.size - 1, 1) / bb)) / lam if bb > 0 else np.inf
    ok = abs(g - 1.0) <= 0.1 or abs(g - 1.0) <= 4 * sd
    return ControllerReplay(
        m, float(np.sqrt(np.mean((a - b) ** 2))), float(np.sqrt(np.mean(a**2))), g, sd, bool(ok), W
    )


def rebuilt_command(controller, y_s: np.ndarray, r_s: np.ndarray) -> np.ndarray:
    """The command the controller issued, rebuilt from the logged ``y`` and ``r`` at the samples (a
    record without ``u``): the controller run on them from its initial state. Off by the
    controller's response to its own sensor noise and ADC error (not in the record) and by its
    integrators' state at the record start (a constant command offset for a loop at rest)."""
    state = controller.initial_state(float(y_s[0]))
    u = np.empty(y_s.size)
    for k in range(y_s.size):
        u[k], state = controller.step(state, float(y_s[k]), float(r_s[k]))
    return u


def noise_response(controller, noise: np.ndarray) -> np.ndarray:
    """The controller's command response to a measurement-noise sequence alone (r = 0, from rest):
    what the rebuilt command is off by when the controller saw ``noise`` more than the record."""
    return rebuilt_command(controller, noise, np.zeros_like(noise)) - rebuilt_command(
        controller, np.zeros_like(noise), np.zeros_like(noise)
    )
