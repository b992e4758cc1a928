"""Temporary adapter: the controller model of :class:`ecocacc.mpc.ocp.EcoOcp` behind the API of
``ecocacc.controller_model`` (see /work/notes/interface.md), for the RTI solver until that module
lands. It calls the OCP's own ``_rk4`` and the same power model, so the RTI and IPOPT optimise
exactly the same problem.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..powertrain import motor_power_model_W
from ..vehicle import motor_speed_radps, rolling_resistance_N


class LegacyControllerModel:
    nx = 2
    np_stage = 3

    def __init__(self, ocp):
        p = ocp.p
        self._ocp = ocp
        self.p, self.pm, self.ts = p, ocp.pm, ocp.ts
        self.nu = 2
        self.input_names = ("motor_torque_Nm", "brake_force_N")
        self.x_scale = np.array([25.0, 250.0])
        self.u_scale = np.array([p.motor_torque_max_Nm, p.brake_force_max_N])
        self.lbu = np.array([-p.motor_torque_max_Nm, 0.0])
        self.ubu = np.array([p.motor_torque_max_Nm, p.brake_force_max_N])
        self.lbx = np.array([0.0, -np.inf])
        self.ubx = np.array([p.max_speed_mps, np.inf])
        self.lbh = np.array([-p.motor_power_max_W])
        self.ubh = np.array([p.motor_power_max_W])
        self.nh = 1

    def step(self, x, u, p):
        v1, s1 = self._ocp._rk4(x[0], x[1], u[0], u[1], p[0], p[1], p[2])
        return ca.vertcat(v1, s1)

    def stage_energy(self, x, u, p):
        v1 = self.step(x, u, p)[0]
        w_mean = 0.5 * (motor_speed_radps(x[0], self.p) + motor_speed_radps(v1, self.p))
        return self.ts * motor_power_model_W(u[0], w_mean, self.pm)

    def path(self, x, u, p):
        return u[0] * x[0] * (self.p.gear_ratio / self.p.wheel_radius_m)

    def terminal_cost(self, xN, pN, spec):
        p = self.p
        cost = 0.0
        if "kinetic" in spec.terminal_costs:
            cost = cost + 0.5 * spec.bk * p.mass_kg * (pN[1] ** 2 - xN[0] ** 2)
        if "distance" in spec.terminal_costs:
            T = spec.horizon_s
            A = p.cd0 * p.air_density_kgpm3 * p.frontal_area_m2 / (2.0 * T * T)
            B = rolling_resistance_N(p)
            S = pN[0] - spec.dmin_m
            cost = cost + (3.0 * A * S * S + B) * (S - xN[1])
        return cost

    def command(self, x0, u0):
        return float(u0[0]), float(max(u0[1], 0.0))
