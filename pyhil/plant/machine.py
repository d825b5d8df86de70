"""Electric machines (ISG, drive motor), quasi-static (paper eq. 8-9).

Generating quadrant: the measured maps are motoring-only; like ADVISOR we mirror them
about T = 0 (equal losses for equal |T| at equal speed), so P_elec = T w eta when
generating and T w / eta when motoring.
"""

from __future__ import annotations

import math

from pyhil.plant.maps import MotorMap


class Machine:
    def __init__(self, mmap: MotorMap) -> None:
        self.name = mmap.name
        self.eta = mmap.eta  # the map's own interpolation (pyhil.plant.maps), at |n|, |T|
        self._max = mmap.max_torque
        self.n_max_rpm = float(mmap.max_speed_rpm[-1])
        self._memo = (-1.0, 0.0)  # the same speed is asked several times per step

    def max_torque_Nm(self, n_rpm: float) -> float:
        n = n_rpm if n_rpm >= 0.0 else -n_rpm
        if n == self._memo[0]:
            return self._memo[1]
        t = self._max(n)
        self._memo = (n, t)
        return t

    def torque_Nm(self, cmd_Nm: float, n_rpm: float) -> float:
        lim = self.max_torque_Nm(n_rpm)
        return lim if cmd_Nm > lim else -lim if cmd_Nm < -lim else cmd_Nm

    def elec_power_W(self, t_Nm: float, n_rpm: float) -> float:
        mech = t_Nm * n_rpm * math.pi / 30.0
        if mech == 0.0:
            return 0.0
        eta = self.eta(abs(n_rpm), abs(t_Nm))
        return mech / eta if mech > 0.0 else mech * eta
