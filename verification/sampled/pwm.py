"""Coast-mode PWM: an H-bridge whose back-EMF acts only while it conducts, one hybrid per duty level."""

from __future__ import annotations

import numpy as np

from servosynth.plants.linear import LinearPlant
from servosynth.verification.sampled.hybrid import Hybrid, content_key
from servosynth.verification.sampled.options import LoopOptions

# duty resolution of the coast-mode PWM model: real duty is quantised, and 10 bits bound the distinct
# dynamics of a run (one set of exponentials each) at a mean-voltage error below Vs / 2048
PWM_DUTY_LEVELS = 1024


def pwm_coast_state(plant: LinearPlant) -> int:
    """The state whose damping a coasting PWM bridge scales (:attr:`LoopOptions.pwm_coast`): the one
    state the input drives, a motor speed with its back-EMF in ``A`` (a voltage input, the armature
    inductance neglected). ValueError says why a plant has none (a current state, a current amplifier),
    as a phrase that follows the field's name ("needs ...")."""
    rows = np.flatnonzero(plant.B[:, 0])
    if rows.size != 1:
        raise ValueError(
            f"needs the input to drive one state, the motor speed (a voltage input, armature "
            f"inductance neglected); B drives {rows.size}"
        )
    j = int(rows[0])
    if not plant.A[j, j] < 0:
        raise ValueError(
            f"needs back-EMF damping on the state the input drives, x{j + 1}: A[{j}][{j}] is "
            f"{plant.A[j, j]:g}, not negative"
        )
    speeds = {e.velocity_index for e in plant.friction}
    if speeds and j not in speeds:
        raise ValueError(
            f"needs the input to drive a motor speed; it drives x{j + 1}, which no friction "
            "element has as its velocity (an armature current?)"
        )
    return j


class Coast:
    """The plant's hybrids under coast-mode PWM (:attr:`LoopOptions.pwm_coast`), one per duty level:
    the back-EMF acts only while the bridge conducts, so the damping ``A[j, j]`` of the driven state
    is scaled by ``1 - pwm_coast (1 - D)``."""

    def __init__(self, base: Hybrid, plant: LinearPlant, loop: LoopOptions, max_substep):
        try:
            self.j = pwm_coast_state(plant)
        except ValueError as exc:
            raise ValueError(f"pwm_coast {exc}") from None
        self.base, self.plant = base, plant
        self.c, self.vs = float(loop.pwm_coast), float(loop.pwm_supply)
        # the base's event grid: the variants only lower one damping term
        self.args = (loop.friction, loop.sensor_lag, max_substep or base.h_max)
        self.content = (content_key(plant), bool(loop.friction), loop.sensor_lag, max_substep, self.c)
        self.used: dict[Hybrid, int] = {}  # variant -> its exponential count when first used here

    def hybrid(self, u: float) -> Hybrid:
        level = min(round(abs(u) / self.vs * PWM_DUTY_LEVELS), PWM_DUTY_LEVELS)
        if level == PWM_DUTY_LEVELS:
            return self.base
        key = (self.content, level)
        h = _COAST_CACHE.get(key)
        if h is None:
            if len(_COAST_CACHE) >= _COAST_CACHE_SIZE:
                _COAST_CACHE.pop(next(iter(_COAST_CACHE)))
            A = self.plant.A.copy()
            A[self.j, self.j] *= 1.0 - self.c * (1.0 - level / PWM_DUTY_LEVELS)
            h = _COAST_CACHE[key] = Hybrid(self.plant, *self.args, A=A)
        if h not in self.used:
            self.used[h] = h.n_expm
        return h

    def n_expm(self) -> int:
        """Exponentials the variants computed in this run."""
        return sum(h.n_expm - n0 for h, n0 in self.used.items())


# variants by plant content: a fit replays equal plants (new objects) many times
_COAST_CACHE: dict[tuple, Hybrid] = {}
_COAST_CACHE_SIZE = 2 * PWM_DUTY_LEVELS  # some 40 kB each with their grids
