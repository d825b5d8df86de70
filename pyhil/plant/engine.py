"""Diesel engine, quasi-static (paper eq. 5-7): fuel from the BSFC map."""

from __future__ import annotations

import math

from pyhil.plant.maps import EngineMap
from pyhil.plant.params import Fuel


class Engine:
    def __init__(self, emap: EngineMap, fuel: Fuel) -> None:
        self.bsfc = emap.bsfc  # the map's own interpolation (pyhil.plant.maps)
        self.full_load_Nm = emap.full_load
        self.n_min_rpm = float(emap.full_load_speed_rpm[0])
        self.n_max_rpm = float(emap.full_load_speed_rpm[-1])
        self.fuel = fuel

    def torque_Nm(self, cmd_Nm: float, n_rpm: float, on: bool) -> float:
        """Delivered torque: the command within [0, full load]; none when off or stalled."""
        if not on or cmd_Nm <= 0.0:
            return 0.0
        return min(cmd_Nm, self.full_load_Nm(n_rpm))

    def fuel_g_per_s(self, t_Nm: float, n_rpm: float) -> float:
        """Eq. 5: m_f = T n b_e / 3.6e6 (power in W, BSFC in g/kWh)."""
        if t_Nm <= 0.0:
            return 0.0
        p_W = t_Nm * n_rpm * math.pi / 30.0
        return p_W * self.bsfc(n_rpm, t_Nm) / 3.6e6

    def efficiency(self, t_Nm: float, n_rpm: float) -> float:
        """Eq. 6: eta = P / (m_f Q_lhv)."""
        mf = self.fuel_g_per_s(t_Nm, n_rpm)
        if mf <= 0.0:
            return 0.0
        return t_Nm * n_rpm * math.pi / 30.0 / (mf * 1e-3 * self.fuel.lhv_MJ_per_kg * 1e6)
