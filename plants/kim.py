"""Kim's flexible-joint robot drive: 4th-order motor-spring-load model built from physical parameters.

J.-G. Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints",
section II. States: x1 = potentiometer volts (Kp·θ), x2 = load velocity (rad/s),
x3 = motor angle / n (rad), x4 = motor velocity / n (rad/s). Input u: amplifier volts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from servosynth.plants.linear import FrictionElement, GearBacklash, LinearPlant


@dataclass(frozen=True)
class KimParameters:
    """Physical parameters of the drive (the paper's section II values are the defaults)."""

    Kp: float = 4.8  # V/rad, potentiometer constant
    R: float = 8.19  # ohm, winding resistance
    Kb: float = 0.0388  # V·s/rad, back-emf constant
    Kt: float = 0.0388  # N·m/A, torque constant
    Ka: float = 6.0  # V/V, amplifier gain
    n: float = 436.7  # gear ratio
    Ks: float = 200.0  # N·m/rad, joint stiffness
    Fm: float = 0.004264  # N·m, motor-side Coulomb friction
    Jm: float = 0.000003  # kg·m², motor inertia
    F: float = 0.207  # N·m, load-side Coulomb friction
    J: float = 0.3  # kg·m², maximum load inertia
    Bm: float = 0.0  # N·m·s/rad, motor viscous friction (not in the paper)
    BL: float = 0.0  # N·m·s/rad, load viscous friction (not in the paper)
    backlash: float = 0.0  # rad of thm/n - th, total gear play in the joint (not in the paper)

    def replace(self, **changes) -> KimParameters:
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def kim_flexible_joint(params: KimParameters | None = None, **overrides) -> LinearPlant:
    """Build eq (1) of the paper from ``params``.

    Motor side (per unit of x4 = ωm/n):
    ``Jm ωm' = Kt (Ka u − Kb ωm)/R − (Ks/n)(θm/n − θ) − Bm ωm + f_m``.
    Load side: ``J ω' = Ks (θm/n − θ) − BL ω + f_L + T_d``.
    Friction torques ``f`` are in N·m; the motor column is 1/(n·Jm) (the paper prints 736
    for 763.3, a misprint). The joint spring carries a :class:`GearBacklash` element of width
    ``backlash`` (0 by default): no spring torque while ``|thm/n - th| <= backlash/2``.
    """
    p = (params or KimParameters()).replace(**overrides)
    motor_damping = p.Kt * p.Kb / (p.R * p.Jm) + p.Bm / p.Jm
    A = np.array(
        [
            [0.0, p.Kp, 0.0, 0.0],
            [-p.Ks / (p.J * p.Kp), -p.BL / p.J, p.Ks / p.J, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [p.Ks / (p.n**2 * p.Jm * p.Kp), 0.0, -p.Ks / (p.n**2 * p.Jm), -motor_damping],
        ]
    )
    B = np.array([0.0, 0.0, 0.0, p.Ka * p.Kt / (p.R * p.Jm * p.n)])
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    load_col = np.array([0.0, 1.0 / p.J, 0.0, 0.0])
    motor_col = np.array([0.0, 0.0, 0.0, 1.0 / (p.n * p.Jm)])
    friction = (
        FrictionElement("motor", p.Fm, 3, motor_col),
        FrictionElement("load", p.F, 1, load_col),
    )
    return LinearPlant(
        A,
        B,
        C,
        friction=friction,
        E_disturbance=load_col,
        state_names=("x1_pot_V", "x2_load_vel", "x3_motor_angle_over_n", "x4_motor_vel_over_n"),
        name="kim_flexible_joint",
        meta={"parameters": p.as_dict(), "output_units": "V", "input_units": "V"},
        # deflection thm/n - th = x3 - x1/Kp; its torque drives the load (1/J) and brakes the motor
        gear_backlash=(
            GearBacklash(
                "joint",
                p.backlash,
                np.array([-1.0 / p.Kp, 0.0, 1.0, 0.0]),
                np.array([0.0, 1.0 / p.J, 0.0, -1.0 / (p.n**2 * p.Jm)]),
                p.Ks,
            ),
        ),  # fmt: skip
    )
