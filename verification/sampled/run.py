"""One run's hybrid trajectory: its current hybrid plant, the events that change its mode, their log.

A :class:`Run` is what a strategy (:mod:`.strategies`) advances: it holds the disturbance input, the
hybrid plant (which coast-mode PWM swaps with the duty), the events logged so far and, when the caller
wants the state between samples, the pieces of the trajectory (start time, state, mode) to rebuild it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servosynth.verification.sampled.hybrid import Hybrid, Mode
from servosynth.verification.sampled.solution import FrictionEvent


@dataclass(frozen=True)
class Disturbance:
    """The torque ``d(t)`` (N·m): its value, the times where its affine pieces change, and the affine
    piece ``(d, d')`` at ``t`` (None for a general function: only :class:`Stiff` integrates it)."""

    d: object
    breakpoints: tuple[float, ...] = ()
    affine: object = None

    @classmethod
    def of(cls, disturbance) -> Disturbance:
        """The supported forms: a float, a Step or Ramp reference (``affine``, ``breakpoints``), or a
        callable ``t -> N·m``."""
        if disturbance is None:
            disturbance = 0.0
        if np.isscalar(disturbance):
            d = float(disturbance)
            return cls(lambda t: d, (), lambda t: (d, 0.0))
        if hasattr(disturbance, "affine") and hasattr(disturbance, "breakpoints"):
            return cls(lambda t: float(disturbance(t)), tuple(disturbance.breakpoints), disturbance.affine)
        if callable(disturbance):
            return cls(lambda t: float(disturbance(t)))
        raise TypeError("disturbance must be a float, a Step/Ramp reference, or a callable t -> N·m")

    def at(self, t: float) -> tuple[float, float]:
        """``(d, d')`` at ``t``: the affine piece, or the value with no slope."""
        return self.affine(t) if self.affine is not None else (self.d(t), 0.0)


class Run:
    """One simulation's hybrid state between strategy steps: the hybrid plant, the event log and the
    trajectory pieces (when ``record``). ``breaks``: the disturbance's breakpoints inside the run."""

    def __init__(self, hyb: Hybrid, disturbance: Disturbance, record: bool, t_end: float = np.inf):
        self.h = hyb
        self.disturbance = disturbance
        self.dist = disturbance.d
        self.breaks = sorted(b for b in disturbance.breakpoints if 0.0 < b < t_end)
        self.record = record
        self.events: list[FrictionEvent] = []
        self.n_events = 0
        self.n_stick = 0
        self.n_contact = 0
        # (t, z, mode key, hybrid): the hybrid changes with the duty under pwm_coast
        self.pieces: list[tuple[float, np.ndarray, tuple, Hybrid]] | None = [] if record else None

    def log(self, old, new, t):
        """Log the change of mode key ``old`` -> ``new`` at ``t`` (one event per friction element that
        changes; simultaneous changes count once)."""
        nf = self.h.nf
        if old[nf:] != new[nf:]:
            self.n_contact += 1
        old, new = old[:nf], new[:nf]
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            if a == b:
                continue
            kind = "stick" if b == 0 else ("breakaway" if a == 0 else "reversal")
            if b == 0:
                self.n_stick += 1
            self.events.append(FrictionEvent(float(t), self.h.elements[i].name, kind))
        if old != new:
            self.n_events += 1

    def event(self, z, mode: Mode, row: int, t: float):
        """Leave ``mode`` by its event row ``row`` at ``t``: the new consistent mode and the state in it."""
        h = self.h
        i = mode.ev_elem[row]
        forced = {}
        contact = mode.key[h.nf :]
        if mode.ev_kind[row] == "c":
            # the spring torque is continuous across the switch: the friction modes stay consistent
            contact = contact[: i - h.nf] + (mode.ev_to[row],) + contact[i - h.nf + 1 :]
            forced = {e: (s,) for e, s in enumerate(mode.key[: h.nf])}
        elif mode.ev_kind[row] == "v":
            z[h.vidx[i]] = 0.0
        else:
            lam = mode.Lam[mode.stuck.index(i)] @ z
            forced[i] = (-1 if lam > 0 else 1,)
        key = h.resolve(z, forced, contact)
        self.log(mode.key, key, t)
        new = h.mode(key)
        z[new.stuck_vidx] = 0.0
        if self.pieces is not None:
            self.pieces.append((t, z.copy(), key, h))
        return z, new

    def check_inputs(self, z, mode: Mode, t: float):
        """After an input jump: keep the mode if still consistent, else resolve it."""
        if self.pieces is not None:
            self.pieces.append((t, z.copy(), mode.key, self.h))
        if not mode.stuck or np.all(np.abs(mode.Lam @ z) <= mode.stuck_levels):
            return mode
        key = self.h.resolve(z, contact=mode.key[self.h.nf :])
        self.log(mode.key, key, t)
        new = self.h.mode(key)
        z[new.stuck_vidx] = 0.0
        if self.pieces is not None:
            self.pieces[-1] = (t, z.copy(), key, self.h)
        return new

    def across_breaks(self, z, mode: Mode, t0: float, L: float, piece):
        """``piece(z, mode, t0, L)`` over ``[t0, t0 + L)`` split at the disturbance's breakpoints (where its
        affine piece changes, an input jump)."""
        tb = t0 + L
        cuts = [b for b in self.breaks if t0 < b < tb - 1e-12]
        for c in cuts + [tb]:
            z, mode = piece(z, mode, t0, c - t0)
            if c != tb:
                z[self.h.iD], z[self.h.id1] = self.disturbance.at(c)
                mode = self.check_inputs(z, mode, c)
            t0 = c
        return z, mode
