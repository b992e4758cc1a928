"""Physically based loss model of a permanent-magnet motor with its inverter.

Used once, by ``scripts/make_motor_map.py``, to build the reference efficiency
map stored under ``ecocacc/data/maps/``; the evaluator reads the stored map and
never this model (so the map is data, as in the ETH QSS Toolbox, and could be
replaced by a measured one with the same layout).

Loss terms of the reference motor (torque T at the shaft, speed ω):

- copper (stator winding, I²R with current ∝ torque): ``k_copper · T²``
- iron: hysteresis ``k_hyst · ω · ψ²`` plus eddy currents ``k_eddy · ω² · ψ²``
  with the relative flux ψ = 1 up to base speed and ψ = ω_b/ω above it
  (field weakening holds the back-EMF at the voltage limit)
- field-weakening copper loss: the d-axis current that weakens the field,
  I_d ∝ (1 − ω_b/ω) above base speed: ``P_fw · (1 − ω_b/ω)²`` (counted
  in the copper group, same winding)
- friction and windage (bearings, seals): ``k_fric · ω``
- inverter: a constant standby part ``P_inv0`` (gate drives, control
  electronics) plus conduction loss ∝ phase current ∝ |T|: ``k_cond · |T|``

The coefficients are fractions of the rated power at the rated point, chosen
to give the shape of published 10-15 kW PMSM maps (peak motor+inverter
efficiency ≈ 94 %, falling steeply at low torque and low speed). They are
our choice, documented here; the BMW i3 preset calibrates scale factors of
the copper, speed-dependent and inverter groups against measured data
(see :mod:`ecocacc.qss.measured`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReferenceMotor:
    """A 12 kW PMSM (the size of the thesis's reference map, §4.2)."""

    power_W: float = 12_000.0
    torque_max_Nm: float = 38.2          # 12 kW / 314.16 rad/s
    base_speed_radps: float = 314.159    # 3000 rpm
    max_speed_radps: float = 837.758     # 8000 rpm
    # loss coefficients (see module docstring for the fractions they encode)
    k_copper_W_per_Nm2: float = 480.0 / 38.2**2     # 4 % of 12 kW at T_max
    k_hyst_W_s: float = 120.0 / 314.159             # 1 % at base speed
    k_eddy_W_s2: float = 60.0 / 314.159**2          # 0.5 % at base speed
    k_fric_W_s: float = 48.0 / 314.159              # 0.4 % at base speed
    fw_copper_W: float = 240.0                      # d-axis copper loss at I_d = I_rated/√2 (half of 480 W)
    inverter_standby_W: float = 60.0                # 0.5 %
    k_cond_W_per_Nm: float = 120.0 / 38.2           # 1 % at T_max

    def losses_W(self, torque_Nm, speed_radps) -> dict[str, np.ndarray]:
        t = np.abs(np.asarray(torque_Nm, float))
        w = np.abs(np.asarray(speed_radps, float))
        wb = self.base_speed_radps
        psi = np.where(w > wb, wb / np.maximum(w, 1e-300), 1.0)
        fw = np.where(w > wb, 1.0 - wb / np.maximum(w, 1e-300), 0.0)
        copper = self.k_copper_W_per_Nm2 * t * t + self.fw_copper_W * fw * fw
        iron = (self.k_hyst_W_s * w + self.k_eddy_W_s2 * w * w) * psi * psi
        friction = self.k_fric_W_s * w
        inverter = self.inverter_standby_W + self.k_cond_W_per_Nm * t
        copper, iron, friction, inverter = np.broadcast_arrays(copper, iron, friction, inverter)
        return {"copper_W": copper, "iron_W": iron, "friction_W": friction, "inverter_W": inverter}
