"""Battery block: open-circuit voltage and internal resistance vs SOC, current from the quadratic.

Terminal power P (> 0 discharging) and the equivalent circuit Voc − R·I give

    P = Voc·I − R·I²   ⇒   I = 2P / (Voc + sqrt(Voc² − 4·R·P))

(the root that tends to P/Voc for small P; the form is free of cancellation).
The electrochemical power is Voc·I = P + R·I² (the ohmic loss R·I² heats
the battery, whichever the direction). R is the discharge or the charge
resistance by the sign of P. SOC is integrated forward:
soc[k+1] = soc[k] − I_k·Ts / (3600·Q). Limits are checked, not clipped:
P > Voc²/(4R) (no real current; the step is given the maximum-power
current I = Voc/(2R) and the unmet power is reported), the pack's
discharge and charge current limits.

R is multiplied by the Arrhenius temperature factor of
:func:`ecocacc.qss.thermal.battery_resistance_factor` (1 at the reference 23 °C).

Voc and R are taken at the SOC at the start of each step (explicit
integration; at 0.1 s steps the SOC changes by ~1e-6 per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import BatteryParams


@dataclass(frozen=True)
class BatteryResult:
    current_A: np.ndarray
    voc_V: np.ndarray
    resistance_ohm: np.ndarray
    terminal_voltage_V: np.ndarray
    chem_power_W: np.ndarray
    loss_W: np.ndarray
    soc: np.ndarray
    """SOC at the start of each step (length n); ``soc_final`` after the last."""
    soc_final: float
    power_limit_W: np.ndarray
    over_power: np.ndarray
    over_current: np.ndarray
    unmet_power_W: np.ndarray


def pack_ocv_V(soc, q: BatteryParams):
    return q.cells_series * np.interp(soc, q.soc_breakpoints, q.cell_ocv_V)


def pack_resistance_ohm(soc, discharging, q: BatteryParams, factor: float = 1.0):
    """Pack resistance; ``factor`` is the temperature factor R(T)/R(T_ref) (ecocacc.qss.thermal)."""
    rd = np.interp(soc, q.soc_breakpoints, q.cell_resistance_discharge_ohm)
    rc = np.interp(soc, q.soc_breakpoints, q.cell_resistance_charge_ohm)
    return factor * q.cells_series / q.cells_parallel * np.where(discharging, rd, rc)


def battery_block(terminal_power_W: np.ndarray, ts_s: float, q: BatteryParams,
                  initial_soc: float | None = None, resistance_factor: float = 1.0) -> BatteryResult:
    P = np.asarray(terminal_power_W, float)
    n = len(P)
    cap_As = q.capacity_Ah * 3600.0
    s0 = q.initial_soc if initial_soc is None else float(initial_soc)
    # SOC recursion soc[k+1] = soc[k] − I_k·Ts/Q with I_k from Voc, R at soc[k], solved by fixed-point
    # passes over the whole trace: the SOC moves ~1e-6 per step, so the current changes by a
    # factor ~1e-9 between passes and three passes reach machine precision.
    soc = np.full(n, s0)
    for _ in range(6):
        sc = np.clip(soc, 0.0, 1.0)
        voc = pack_ocv_V(sc, q)
        res = pack_resistance_ohm(sc, P >= 0, q, resistance_factor)
        disc = voc * voc - 4.0 * res * P
        over_p = disc < 0.0
        with np.errstate(invalid="ignore"):
            cur = np.where(over_p, voc / (2.0 * np.where(res > 0, res, 1.0)),
                           2.0 * P / (voc + np.sqrt(np.maximum(disc, 0.0))))
        new = s0 - np.concatenate([[0.0], np.cumsum(cur[:-1])]) * ts_s / cap_As
        done = np.max(np.abs(new - soc)) < 1e-15 if n else True
        soc = new
        if done:
            break
    unmet = np.where(over_p, P - (voc * cur - res * cur * cur), 0.0)
    with np.errstate(divide="ignore"):
        p_max = np.where(res > 0, voc * voc / (4.0 * np.where(res > 0, res, 1.0)), np.inf)
    s = float(soc[-1] - cur[-1] * ts_s / cap_As) if n else s0
    i_dis = q.cells_parallel * q.cell_current_max_discharge_A
    i_chg = q.cells_parallel * q.cell_current_max_charge_A
    over_i = (cur > i_dis) | (cur < -i_chg)
    loss = res * cur * cur
    chem = voc * cur
    return BatteryResult(cur, voc, res, voc - res * cur, chem, loss, soc, s, p_max, over_p, over_i, unmet)
