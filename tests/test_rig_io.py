"""One sensor/actuator mapping for every bus (pyhil.rig.io), units converted in one
place (the binding; the DBC's scaling for frames), range errors reported and counted."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import pyhil
from pyhil.can.codec import EncodeRangeError, FrameCodec, signal_range
from pyhil.can.dbc import load_dbc
from pyhil.can.simbus import SimBus
from pyhil.controller import Outputs, RawInputs, RawOutputs, Vcu
from pyhil.plant.params import Params
from pyhil.plant.powertrain import Commands, Plant
from pyhil.rig.io import ACTUATORS, SENSOR_FRAMES, Readings, actuate, actuate_frame, read_sensors
from pyhil.rig.nodes import RigNodes

PKG = Path(pyhil.__file__).parent
DB = load_dbc()
RAW_IN = {name for name, _ in RawInputs._fields_}


def plant(soc: float = 0.55) -> Plant:
    p = Plant(Params(), 13100.0, 0.0, soc, None)
    p.body.v_mps = 40 / 3.6
    p.eng_spd_rpm, p.eng_trq_Nm, p.isg_trq_Nm, p.tm_trq_Nm, p.batt_W = 1400.0, 420.3, -180.27, 355.55, 61e3
    return p


def test_the_sensors_read_the_plant_in_physical_units():
    p = plant()
    r = read_sensors(p, 0.4321, Readings())
    assert r.veh_spd_kmh == pytest.approx(40.0)
    assert r.acc_pedal_pct == pytest.approx(43.21) and r.brk_pedal_pct == 0.0
    assert read_sensors(p, -0.25, Readings()).brk_pedal_pct == pytest.approx(25.0)
    assert r.tm_spd_rpm == pytest.approx(40 / 3.6 / 0.464 * 5.33 * 30 / 3.141592653589793)
    assert r.soc_pct == pytest.approx(55.0)
    assert (r.eng_spd_rpm, r.eng_trq_act_Nm, r.isg_trq_act_Nm, r.tm_trq_act_Nm) == (1400.0, 420.3, -180.27, 355.55)
    assert r.pack_i_A == pytest.approx(61e3 / p.battery.voc_V)
    assert r.p_dis_max_kW == pytest.approx(p.battery.power_limits_W()[0] / 1e3)


def test_binding_and_dbc_give_the_controller_the_same_raw_values():
    """The ideal bus converts with the binding, the frame buses with the DBC's scaling:
    for every signal both carry, the same raw value (not code compared with itself: the
    binding's factors are written in Python, the DBC's in the .dbc file)."""
    r = read_sensors(plant(), 0.4321, Readings())
    raw = r.to_raw()
    checked = 0
    for message, pairs in SENSOR_FRAMES.items():
        msg = DB.get_message_by_name(message)
        values = {sig: getattr(r, attr) for sig, attr in pairs}
        data = msg.encode({**values, "alive_counter": 0, "checksum": 0}, strict=False)
        dbc_raw = msg.decode(data, scaling=False)
        for sig, _ in pairs:
            if sig in RAW_IN:
                assert getattr(raw, sig) == dbc_raw[sig], f"{message}.{sig}"
                checked += 1
    assert checked == len(RAW_IN - {"valid"}), "every controller input (but valid, the frames' freshness)"


def test_outputs_and_command_frames_reach_the_actuators_alike():
    raw = RawOutputs(tm_trq_dNm=-1234, isg_trq_dNm=-567, eng_trq_dNm=890, eng_spd_req_rpm=1450, brk_fric_daNm=321,
                     eng_on=1, clutch_closed=1)
    a = actuate(Outputs.from_raw(raw), Commands())
    assert (a.tm_trq_Nm, a.isg_trq_Nm, a.eng_trq_Nm, a.eng_spd_req_rpm, a.brk_wheel_Nm) == (-123.4, -56.7, 89.0,
                                                                                         1450, 3210.0)
    assert a.eng_on is True and a.clutch is True
    codec = FrameCodec(DB)
    b = Commands()
    for message, fields in ACTUATORS.items():
        signals = {sig: getattr(a, field) for field, _, sig, _ in fields}
        fid, data = codec.encode(message, signals)
        actuate_frame(message, codec.decode(fid, data), b)
    assert b == a


def test_no_module_but_the_binding_writes_fixed_point_fields():
    """The ideal bus in runner.py wrote the controller's raw inputs itself (floor here,
    round there) and converted its raw outputs again: units belong to the binding."""
    fixed = {n for s in (RawInputs, RawOutputs) for n, _ in s._fields_ if re.search(r"_(pml|dNm|daNm|c01kmh|c01pct|hW)$", n)}
    unit_field = re.compile(r"\.(?:" + "|".join(sorted(fixed)) + r")\s*=[^=]")
    offenders = [f"{p.relative_to(PKG)}:{i}" for p in PKG.rglob("*.py") if "controller" not in p.parts
                 for i, line in enumerate(p.read_text().splitlines(), 1) if unit_field.search(line)]
    assert offenders == []


def test_the_codec_refuses_an_out_of_range_value():
    """cantools with strict=False sent SoC 250 % as it came."""
    with pytest.raises(EncodeRangeError, match=r"BMS_Status\.soc_c01pct = 250 % outside its range \[0, 100\] %"):
        FrameCodec(DB).encode("BMS_Status", {"soc_c01pct": 250.0})
    with pytest.raises(EncodeRangeError, match="tm_trq_req_dNm"):
        FrameCodec(DB).encode("VCU_PtCmd", {"tm_trq_req_dNm": 1e6})  # past the raw bits: was OverflowError


def test_a_codec_may_saturate_or_allow_and_counts():
    sat = FrameCodec(DB, out_of_range="saturate")
    fid, data = sat.encode("BMS_Status", {"soc_c01pct": 250.0, "pack_v_dV": 330.0})
    assert sat.decode(fid, data)["soc_c01pct"] == 100.0
    allow = FrameCodec(DB, out_of_range="allow")
    fid, data = allow.encode("BMS_Status", {"soc_c01pct": 250.0})
    assert allow.decode(fid, data)["soc_c01pct"] == 250.0, "a broken sensor, sent on purpose"
    assert sat.range_errors == allow.range_errors == {"BMS_Status.soc_c01pct": 1}
    with pytest.raises(EncodeRangeError, match="raw bits"):
        allow.encode("BMS_Status", {"soc_c01pct": 700.0})  # 70000 > 65535


def test_signal_range_is_the_dbc_range_within_the_raw_bits():
    msg = DB.get_message_by_name("VCU_AuxCmd")
    assert signal_range(msg.get_signal_by_name("brk_fric_req_daNm")) == (0, 655350)
    assert signal_range(msg.get_signal_by_name("eng_spd_req_rpm")) == (0, 3000)
    bms = DB.get_message_by_name("BMS_Status")
    assert signal_range(bms.get_signal_by_name("pack_i_dA")) == pytest.approx((-3276.8, 3276.7))


def test_the_rig_nodes_saturate_and_count_out_of_range_values(lib):
    """A plant beyond a signal's range (SoC 250 %, a pack current of 5000 A): the frame
    carries the range's end, and each frame sent so is counted."""
    p = plant(soc=2.5)
    p.batt_W = 5000.0 * p.battery.voc_V
    nodes = RigNodes(p, SimBus(Vcu(lib), DB), DB)
    for k in range(4):  # BMS_Status every 20 ms: slots 0 and 2
        nodes.step(k * 0.01, 0.0, Commands())
    stats = nodes.statistics()
    assert stats["range_errors_by_signal"] == {"BMS_Status.pack_i_dA": 2, "BMS_Status.soc_c01pct": 2}
    assert stats["range_errors"] == 4
    bms = DB.get_message_by_name("BMS_Status")
    block = nodes._build(40)
    data = next(d for fid, d in block if fid == bms.frame_id)
    decoded = bms.decode(data)
    assert decoded["soc_c01pct"] == 100.0 and decoded["pack_i_dA"] == pytest.approx(3276.7)
