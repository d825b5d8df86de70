"""The series mode's APU operating line: per electric power, the engine point of least
fuel inside the optimal area (paper section 4.3). Used by the table generator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pyhil.design.area import OptimalArea
from pyhil.plant.maps import DataFileError, EngineMap, MotorMap


@dataclass(frozen=True)
class ApuLine:
    """Series-mode operating line: for each APU electric power, the engine point of
    least fuel inside the optimal area and within the ISG's torque."""

    power_kW: np.ndarray  # electric power at the ISG terminals
    speed_rpm: np.ndarray
    torque_Nm: np.ndarray  # engine torque (= minus ISG torque)


def apu_line(
    engine: EngineMap, isg: MotorMap, area: OptimalArea, p_min_kW: float, p_max_kW: float, points: int = 9
) -> ApuLine:
    speeds = np.arange(area.speed_rpm[0], area.speed_rpm[-1] + 1.0, 25.0)
    p_out, n_out, t_out = [], [], []
    for p_kw in np.linspace(p_min_kW, p_max_kW, points):
        best: tuple[float, float, float] | None = None
        for n in speeds:
            w = n * math.pi / 30.0
            lo, hi = area.te_min(n), area.te_max(n)
            # Iterate the electric/mechanical split once: efficiency depends on torque.
            # The ISG's efficiency as the plant has it (MotorMap.efficiency_at: bilinear).
            t = p_kw * 1e3 / w / 0.9
            t = p_kw * 1e3 / w / isg.efficiency_at(n, t)
            if t < lo or t > hi or t > isg.max_torque(n):
                continue
            fuel = engine.bsfc(n, t) * t * w
            if best is None or fuel < best[0]:
                best = (fuel, n, t)
        if best is None:
            raise DataFileError(f"no APU operating point for {p_kw:.1f} kW inside the optimal area")
        p_out.append(p_kw)
        n_out.append(best[1])
        t_out.append(best[2])
    return ApuLine(np.asarray(p_out), np.asarray(n_out), np.asarray(t_out))
