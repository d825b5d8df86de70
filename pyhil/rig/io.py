"""What the controller's sensors read from the plant, and how its commands reach the
plant's actuators: the one mapping every bus uses.

Sensors: `read_sensors` fills a `Readings` (the controller's inputs in physical units,
pyhil.controller.Inputs, plus what the rig's frames carry besides) from the plant.
The ideal bus hands them to the controller's step function, where the binding converts
them to fixed point (pyhil.controller.binding, the one place for that); the frame
buses put them into the rig's messages by SENSOR_FRAMES, and the DBC's scaling (cantools)
makes the frames' raw values.

Actuators: the controller's commands, as `Outputs` (ideal bus) or as the signals of
its command frames (every other bus, after the actuator nodes' checks), go to the
plant's `Commands` by ACTUATORS.

Units are the DBC's physical units throughout: km/h, rpm, Nm, %, kW, V, A.
"""

from __future__ import annotations

from dataclasses import dataclass
from operator import attrgetter

from pyhil.controller import Inputs, Outputs
from pyhil.plant.powertrain import Commands, Plant


@dataclass
class Readings(Inputs):
    """The controller's inputs and the other signals of the rig's frames."""

    isg_spd_rpm: float = 0.0
    pack_v_V: float = 0.0
    pack_i_A: float = 0.0  # positive discharging
    eng_running: bool = False
    tm_fault: int = 0
    isg_fault: int = 0


# The rig's messages, in sending order: (DBC signal, Readings attribute) for each
# signal but the alive counter and the checksum.
SENSOR_FRAMES: dict[str, tuple[tuple[str, str], ...]] = {
    "DRV_Pedal": (("acc_pedal_pml", "acc_pedal_pct"), ("brk_pedal_pml", "brk_pedal_pct"),
                  ("charge_event", "charge_event")),
    "CHS_Speed": (("veh_spd_c01kmh", "veh_spd_kmh"),),
    "TMC_Status": (("tm_spd_rpm", "tm_spd_rpm"), ("tm_trq_act_dNm", "tm_trq_act_Nm"), ("tm_fault", "tm_fault")),
    "TMC_Limits": (("tm_trq_mot_max_dNm", "tm_trq_mot_max_Nm"), ("tm_trq_gen_max_dNm", "tm_trq_gen_max_Nm")),
    "ISG_Status": (("isg_spd_rpm", "isg_spd_rpm"), ("isg_trq_act_dNm", "isg_trq_act_Nm"), ("isg_fault", "isg_fault")),
    "ISG_Limits": (("isg_trq_mot_max_dNm", "isg_trq_mot_max_Nm"), ("isg_trq_gen_max_dNm", "isg_trq_gen_max_Nm")),
    "ECU_Status": (("eng_spd_rpm", "eng_spd_rpm"), ("eng_trq_act_dNm", "eng_trq_act_Nm"), ("eng_running", "eng_running")),
    "BMS_Status": (("soc_c01pct", "soc_pct"), ("pack_v_dV", "pack_v_V"), ("pack_i_dA", "pack_i_A")),
    "BMS_Limits": (("p_dis_max_hW", "p_dis_max_kW"), ("p_chg_max_hW", "p_chg_max_kW")),
}

# The plant's actuators: (Commands field, Outputs attribute, command frame signal, type).
ACTUATORS: dict[str, tuple[tuple[str, str, str, type], ...]] = {
    "VCU_PtCmd": (("tm_trq_Nm", "tm_trq_Nm", "tm_trq_req_dNm", float),
                  ("isg_trq_Nm", "isg_trq_Nm", "isg_trq_req_dNm", float),
                  ("eng_trq_Nm", "eng_trq_Nm", "eng_trq_req_dNm", float),
                  ("eng_on", "eng_on", "eng_on_req", bool),
                  ("clutch", "clutch_closed", "clutch_req", bool)),
    "VCU_AuxCmd": (("brk_wheel_Nm", "brk_fric_wheel_Nm", "brk_fric_req_daNm", float),
                   ("eng_spd_req_rpm", "eng_spd_req_rpm", "eng_spd_req_rpm", float)),
}


def read_sensors(plant: Plant, acc: float, r: Readings) -> Readings:
    """The plant now, as the sensors see it; `acc` the driver's pedal in [-1, 1]
    (positive: accelerator, negative: brake). Exact values: the buses quantise."""
    body, bat = plant.body, plant.battery
    n = body.shaft_rpm()
    n_eng = plant.eng_spd_rpm
    r.acc_pedal_pct = acc * 100.0 if acc > 0.0 else 0.0
    r.brk_pedal_pct = -acc * 100.0 if acc < 0.0 else 0.0
    r.veh_spd_kmh = body.v_mps * 3.6
    r.tm_spd_rpm = n
    r.eng_spd_rpm = r.isg_spd_rpm = n_eng
    # What the machines delivered in the last step (the controller's torque monitoring).
    r.tm_trq_act_Nm = plant.tm_trq_Nm
    r.isg_trq_act_Nm = plant.isg_trq_Nm
    r.eng_trq_act_Nm = plant.eng_trq_Nm
    r.eng_running = plant.eng_trq_Nm > 0.0
    r.tm_trq_mot_max_Nm = r.tm_trq_gen_max_Nm = plant.tm.max_torque_Nm(n)
    r.isg_trq_mot_max_Nm = r.isg_trq_gen_max_Nm = plant.isg.max_torque_Nm(n_eng)
    r.soc_pct = bat.soc * 100.0
    p_dis, p_chg = bat.power_limits_W()
    r.p_dis_max_kW = p_dis * 1e-3
    r.p_chg_max_kW = p_chg * 1e-3
    r.pack_v_V = bat.voc_V
    r.pack_i_A = plant.batt_W / bat.voc_V
    return r


def sensor_values(message: str):
    """A function giving the values of `message`'s signals (SENSOR_FRAMES order) from a
    Readings, as a tuple."""
    attrs = [a for _, a in SENSOR_FRAMES[message]]
    get = attrgetter(*attrs)
    if len(attrs) == 1:
        return lambda r: (get(r),)
    return get


_FIELDS = tuple(f for fields in ACTUATORS.values() for f, _, _, _ in fields)
_FROM_OUTPUTS = attrgetter(*(out for fields in ACTUATORS.values() for _, out, _, _ in fields))


def actuate(o: Outputs, cmd: Commands) -> Commands:
    """The controller's outputs (ideal bus) as the actuators take them (Outputs holds
    them in the actuators' types already)."""
    for field, value in zip(_FIELDS, _FROM_OUTPUTS(o), strict=True):
        setattr(cmd, field, value)
    return cmd


def actuate_frame(message: str, signals: dict, cmd: Commands) -> Commands:
    """A command frame's decoded signals (physical) as the actuators take them."""
    for field, _, sig, kind in ACTUATORS[message]:
        setattr(cmd, field, kind(signals[sig]))
    return cmd


__all__ = ["ACTUATORS", "SENSOR_FRAMES", "Readings", "actuate", "actuate_frame", "read_sensors", "sensor_values"]
