"""Rint battery pack (paper eq. 10-14), from the A123 LFP cell scaled to the pack."""

from __future__ import annotations

import math

from pyhil.plant.interp import Lut1
from pyhil.plant.maps import CellData
from pyhil.plant.params import Pack


class Battery:
    """State: SoC (fraction). `capacity_Ah` is the Q0 of eq. 13; the electrical
    parameters are those of the `pack` (a capacity override in a scenario changes the
    SoC bookkeeping only, as the paper's 10 Ah run does)."""

    # Current limits of the pack as multiples of its capacity (project choice).
    DIS_C_RATE = 5.0
    CHG_C_RATE = 3.0

    def __init__(self, cell: CellData, pack: Pack, soc: float, capacity_Ah: float | None = None) -> None:
        ns = pack.cells_series
        k = cell.capacity_Ah / pack.capacity_Ah  # parallel strings, as a capacity ratio
        self.voc = Lut1(cell.ocv_soc, [v * ns for v in cell.ocv_V])
        self.r_dis = Lut1(cell.r_soc, [r * ns * k for r in cell.r_dis_ohm])
        self.r_chg = Lut1(cell.r_soc, [r * ns * k for r in cell.r_chg_ohm])
        self.pack = pack
        self.capacity_Ah = capacity_Ah if capacity_Ah is not None else pack.capacity_Ah
        self.i_dis_max_A = self.DIS_C_RATE * pack.capacity_Ah
        self.i_chg_max_A = self.CHG_C_RATE * pack.capacity_Ah
        self.soc = soc
        self.energy_kWh = 0.0  # eq. 14, Voc * I integrated (discharge positive)
        self.current_A = self.voltage_V = 0.0
        self.limited = False
        self._refresh()

    SOC_REFRESH = 1e-4  # Voc and R change by far less than their accuracy within 0.01 %

    def _refresh(self) -> None:
        """Voc and R at the present SoC, looked up again when the SoC has moved."""
        soc = self.soc
        self._soc_at_refresh = soc
        self.voc_V = self.voc(soc)
        self.rdis_ohm = self.r_dis(soc)
        self.rchg_ohm = self.r_chg(soc)
        self._limits = self._compute_limits()

    def current_for_power(self, p_W: float) -> tuple[float, bool]:
        """Eq. 11: I = (Voc - sqrt(Voc^2 - 4 R P)) / 2R; beyond the pack's maximum
        power the current of that maximum (flagged)."""
        voc = self.voc_V
        r = self.rdis_ohm if p_W >= 0.0 else self.rchg_ohm
        disc = voc * voc - 4.0 * r * p_W
        if disc < 0.0:
            return voc / (2.0 * r), True
        return (voc - math.sqrt(disc)) / (2.0 * r), False

    def step(self, p_W: float, dt_s: float) -> bool:
        """Draw p_W (> 0 discharging) for dt_s; True when the power was beyond the
        pack's maximum (the current is then that of the maximum-power point)."""
        i, limited = self.current_for_power(p_W)
        voc = self.voc_V
        r = self.rdis_ohm if i >= 0.0 else self.rchg_ohm
        eta = self.pack.eta_discharge if i >= 0.0 else self.pack.eta_charge
        self.soc -= i * dt_s * eta / (self.capacity_Ah * 3600.0)  # eq. 13
        self.energy_kWh += voc * i * dt_s / 3.6e6
        self.current_A, self.voltage_V, self.limited = i, voc - i * r, limited
        if abs(self.soc - self._soc_at_refresh) > self.SOC_REFRESH:
            self._refresh()
        return limited

    def power_limits_W(self) -> tuple[float, float]:
        """(discharge, charge) power at the current limits, tapered near empty/full."""
        return self._limits

    def _compute_limits(self) -> tuple[float, float]:
        voc = self.voc_V
        p_dis = voc * self.i_dis_max_A - self.i_dis_max_A ** 2 * self.rdis_ohm
        p_chg = voc * self.i_chg_max_A + self.i_chg_max_A ** 2 * self.rchg_ohm
        dis_taper = min(1.0, max(0.0, (self.soc - 0.05) / 0.05))
        chg_taper = min(1.0, max(0.0, (0.98 - self.soc) / 0.05))
        return p_dis * dis_taper, p_chg * chg_taper
