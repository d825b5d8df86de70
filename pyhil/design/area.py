"""The engine's optimal work area (paper section 4, Fig. 7), derived from the BSFC map.

Used by the firmware table generator (pyhil.codegen.tables), the rig's statistics and
the report's engine plot.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pyhil.plant.interp import Lut1
from pyhil.plant.maps import DataFileError, EngineMap
from pyhil.plant.params import Params


@dataclass(frozen=True)
class OptimalArea:
    """Engine optimal work area [Te_min(n), Te_max(n)] (paper section 4, Fig. 7)."""

    speed_rpm: np.ndarray
    te_min_Nm: np.ndarray  # the BSFC contour (230 g/kWh by default)
    te_max_Nm: np.ndarray  # the optimal (minimum-BSFC) curve

    @cached_property
    def _lo(self) -> Lut1:
        return Lut1(self.speed_rpm, self.te_min_Nm)

    @cached_property
    def _hi(self) -> Lut1:
        return Lut1(self.speed_rpm, self.te_max_Nm)

    def te_min(self, n_rpm: float) -> float:
        """The lower boundary at a speed (piecewise linear, clamped), as the firmware's table."""
        return self._lo(n_rpm)

    def te_max(self, n_rpm: float) -> float:
        """The upper boundary at a speed (piecewise linear, clamped), as the firmware's table."""
        return self._hi(n_rpm)


def optimal_area(engine: EngineMap, params: Params) -> OptimalArea:
    """Derive both boundaries per map speed on a fine torque grid, reading the map
    between its points with its one interpolation (EngineMap.bsfc)."""
    contour = params.engine_area.bsfc_contour_g_per_kWh
    band = params.engine_area.optimum_band_g_per_kWh
    t_fine = np.linspace(engine.torque_Nm[0], engine.torque_Nm[-1], 2001)
    te_min, te_max = [], []
    for n in engine.speed_rpm:
        b = np.array([engine.bsfc(n, t) for t in t_fine])
        t_cap = engine.full_load(n)
        b = np.where(t_fine <= t_cap, b, np.inf)
        below = np.nonzero(b <= contour)[0]
        if below.size == 0:
            raise DataFileError(f"engine map: no point at {n:g} rpm reaches {contour:g} g/kWh")
        t_lo = t_fine[below[0]]
        t_hi = t_fine[np.nonzero(b <= b.min() + band)[0][0]]
        te_min.append(t_lo)
        te_max.append(max(t_hi, t_lo))
    return OptimalArea(engine.speed_rpm.copy(), np.asarray(te_min), np.asarray(te_max))
