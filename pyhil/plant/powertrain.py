"""The whole plant: engine + ISG on one shaft, clutch, drive motor, battery, vehicle."""

from __future__ import annotations

from dataclasses import dataclass

from pyhil.plant import maps
from pyhil.plant.battery import Battery
from pyhil.plant.engine import Engine
from pyhil.plant.machine import Machine
from pyhil.plant.params import Params
from pyhil.plant.vehicle import Longitudinal


@dataclass
class Commands:
    """Actuator commands as the plant receives them (physical, signed at each shaft)."""

    tm_trq_Nm: float = 0.0
    isg_trq_Nm: float = 0.0
    eng_trq_Nm: float = 0.0
    eng_spd_req_rpm: float = 0.0
    brk_wheel_Nm: float = 0.0
    eng_on: bool = False
    clutch: bool = False


class Plant:
    def __init__(self, params: Params, mass_kg: float, grade_pct: float, soc: float,
                 capacity_Ah: float | None) -> None:
        self.params = params
        self.engine = Engine(maps.load_engine(params), params.fuel)
        self.isg = Machine(maps.load_motor("isg", params))
        self.tm = Machine(maps.load_motor("tm", params))
        self.battery = Battery(maps.load_cell(), params.pack, soc, capacity_Ah)
        self.body = Longitudinal(params.vehicle, mass_kg, grade_pct)
        self.aux_W = params.vehicle.aux_load_kW * 1e3
        # Last step's results, for sensors and the trace.
        self.eng_spd_rpm = 0.0
        self.eng_trq_Nm = 0.0
        self.isg_trq_Nm = 0.0
        self.tm_trq_Nm = 0.0
        self.brk_Nm = 0.0
        self.batt_W = 0.0
        self.fuel_g = 0.0
        self.fuel_rate_g_s = 0.0
        self.clutch = False
        self.power_limited = False

    def step(self, c: Commands, dt_s: float) -> None:
        n_shaft = self.body.shaft_rpm()
        if c.clutch:
            n_eng = n_shaft
        elif c.eng_on:
            n_eng = c.eng_spd_req_rpm  # the ISG holds the APU's speed set-point
        else:
            n_eng = 0.0
        te = self.engine.torque_Nm(c.eng_trq_Nm, n_eng, c.eng_on)
        tisg = self.isg.torque_Nm(c.isg_trq_Nm, n_eng) if n_eng > 0.0 else 0.0
        tm = self.tm.torque_Nm(c.tm_trq_Nm, n_shaft)
        shaft = tm + (te + tisg if c.clutch else 0.0)
        p_b = self.tm.elec_power_W(tm, n_shaft) + self.isg.elec_power_W(tisg, n_eng) + self.aux_W
        self.power_limited = self.battery.step(p_b, dt_s)
        self.fuel_rate_g_s = self.engine.fuel_g_per_s(te, n_eng)
        self.fuel_g += self.fuel_rate_g_s * dt_s
        self.body.step(shaft, c.brk_wheel_Nm, dt_s)
        self.eng_spd_rpm, self.eng_trq_Nm, self.isg_trq_Nm, self.tm_trq_Nm = n_eng, te, tisg, tm
        self.brk_Nm, self.batt_W, self.clutch = c.brk_wheel_Nm, p_b, c.clutch

    @property
    def fuel_L(self) -> float:
        return self.fuel_g / 1000.0 / self.params.fuel.density_kg_per_L
