"""The safety layer's hooks on their own, as panda tests its safety code: any inputs,
any proposal from a (possibly wrong) strategy; after vcu_safety_tx the rules hold."""

from __future__ import annotations

import ctypes as C
import math

import hypothesis.strategies as st
import numpy as np
from hypothesis import given, settings

from pyhil.codegen.tables import build_tables
from pyhil.controller import SRC_ALL, Fault, RawInputs, RawOutputs, Src, Vcu, load_library
from pyhil.plant.params import Params

LIB = load_library()
CAL = Vcu.default_calib(LIB)
ETA = 0.90
I16 = st.integers(-32768, 32767)
U16 = st.integers(0, 65535)


def rpm_inputs():
    """Inputs biased towards driving: mostly every source fresh and the accelerator in
    range, so that the drive rules are exercised and not only "no drive allowed"."""
    return st.builds(
        dict,
        valid=st.just(SRC_ALL) | st.just(SRC_ALL) | st.integers(0, SRC_ALL),
        acc_pedal_pml=st.integers(0, 5) | st.integers(0, 1000) | st.integers(0, 1100),
        brk_pedal_pml=st.just(0) | st.just(0) | st.integers(0, 1100),
        tm_spd_rpm=st.integers(-3200, 3200), eng_spd_rpm=st.integers(0, 3000),
        tm_trq_mot_max_dNm=st.integers(0, 30000), tm_trq_gen_max_dNm=st.integers(0, 30000),
        isg_trq_mot_max_dNm=st.integers(0, 6000), isg_trq_gen_max_dNm=st.integers(0, 6000),
        p_dis_max_hW=st.integers(0, 3000), p_chg_max_hW=st.integers(0, 3000),
        tm_trq_act_dNm=I16, isg_trq_act_dNm=I16, eng_trq_act_dNm=I16,
    )


def proposals():
    return st.builds(
        dict,
        tm_trq_dNm=I16, isg_trq_dNm=I16, eng_trq_dNm=I16, eng_spd_req_rpm=st.integers(0, 3000),
        brk_fric_daNm=U16, eng_on=st.integers(0, 1), clutch_closed=st.integers(0, 1),
        fault_flags=st.sampled_from([0, 0, 0, int(Fault.SAFE_STOP)]),
    )


def elec_kw(t_dNm: int, n: float) -> float:
    mech = t_dNm / 10 * n * math.pi / 30 / 1e3
    return mech / ETA if mech > 0 else mech * ETA


# The drive motor's peak torque and the engine's full load as the plant's maps hold
# them (pyhil.plant.maps reads the data the generated C tables come from), in dNm.
_TABLES = build_tables(Params())


def curve_dNm(name: str, x: float) -> float:
    xs, ys = _TABLES[name]
    return float(np.interp(x, xs, ys))


# 400 examples at least; the long profile (make test-long) more.
@settings(max_examples=max(400, settings().max_examples), deadline=None)
@given(steps=st.lists(st.tuples(rpm_inputs(), proposals()), min_size=1, max_size=12))
def test_any_proposal_leaves_within_the_rules(steps):
    """docs/safety.md's rules, checked from the inputs and the layer's documented
    latches alone (a driver model kept here), on any proposal a wrong strategy makes."""
    state = C.create_string_buffer(LIB.vcu_sizeof_safety())
    LIB.vcu_safety_init(state)
    # every example starts with the driver seen releasing the accelerator, all sources fresh
    first = RawInputs(valid=SRC_ALL)
    LIB.vcu_safety_rx(state, C.byref(CAL), C.byref(first), C.byref(C.c_uint32(0)))
    LIB.vcu_safety_tx(state, C.byref(CAL), C.byref(first), C.byref(RawOutputs()))
    wait = False
    prev_drive = 0.0
    clutch_prev = False
    for fields, prop in steps:
        i = RawInputs(**fields)
        valid = i.valid

        def ok(src: int, valid: int = valid) -> bool:
            return bool(valid & src)

        pedal = ok(Src.PEDAL)
        needed = Src.TM | Src.TM_LIM | Src.BMS | Src.BMS_LIM | Src.PEDAL
        # the driver model before this step's output hook
        if (valid & needed) != needed or (pedal and i.acc_pedal_pml > 1000):
            wait = True
        elif pedal and i.acc_pedal_pml <= CAL.pedal_deadband_pml:
            wait = False
        faults = C.c_uint32(0)
        acc_for_strategy = LIB.vcu_safety_rx(state, C.byref(CAL), C.byref(i), C.byref(faults))
        if wait:
            assert acc_for_strategy == 0, "the strategy sees an accelerator while the layer waits"
        o = RawOutputs(**prop)
        LIB.vcu_safety_tx(state, C.byref(CAL), C.byref(i), C.byref(o))
        stop = not ok(Src.TM) or not ok(Src.BMS) or bool(prop["fault_flags"]) or bool(o.fault_flags & Fault.TORQUE_MON)
        if stop:
            wait = True  # a safe stop latches the release wait too
        clutched = bool(o.clutch_closed)
        drive = o.tm_trq_dNm + ((o.eng_trq_dNm + o.isg_trq_dNm) if clutched else 0)
        pushes = o.tm_trq_dNm > 0 or (clutched and (o.eng_trq_dNm != 0 or o.isg_trq_dNm > 0))
        if wait or not pedal:
            assert not pushes, "drive torque while waiting for the driver"
        if pedal and min(i.brk_pedal_pml, 1000) > CAL.pedal_deadband_pml:
            assert not pushes, "R1: braking with torque towards the wheels (per machine)"
        if o.tm_trq_dNm < 0:
            assert i.tm_spd_rpm > CAL.regen_spd_min_rpm, "R3: regen against the rotation"
        if stop:
            assert o.tm_trq_dNm == o.isg_trq_dNm == o.eng_trq_dNm == 0 and not clutched, "safe stop"
        if not ok(Src.ENG) or not ok(Src.ISG):
            assert o.eng_trq_dNm == o.isg_trq_dNm == 0 and not clutched, "R4: engine side lost"
        if clutched:
            lo = CAL.clutch_hold_min_rpm if clutch_prev else CAL.eng_spd_min_rpm
            assert lo <= i.tm_spd_rpm <= CAL.eng_spd_max_rpm, "R4: clutch"
        if o.eng_trq_dNm > 0:
            assert CAL.eng_spd_min_rpm <= i.eng_spd_rpm and o.eng_on, "R4: fuel"
            assert not clutched or i.tm_spd_rpm >= CAL.eng_spd_min_rpm, "R4: fuel, clutched"
        if not clutched:
            assert 0 <= o.eng_trq_dNm <= max(-o.isg_trq_dNm, 0), "R4: APU shaft balance"
        curve = curve_dNm("tm_max", abs(i.tm_spd_rpm))
        mot = min(i.tm_trq_mot_max_dNm, curve) if ok(Src.TM_LIM) else 0
        gen = min(i.tm_trq_gen_max_dNm, curve) if ok(Src.TM_LIM) else 0
        assert -gen - 2 <= o.tm_trq_dNm <= mot + 2, "R6: drive motor limits and curve (0.2 Nm: the C table rounds)"
        im = i.isg_trq_mot_max_dNm if ok(Src.ISG_LIM) else 0
        ig = i.isg_trq_gen_max_dNm if ok(Src.ISG_LIM) else 0
        assert -ig <= o.isg_trq_dNm <= im, "R6: ISG limits"
        n_eng = i.tm_spd_rpm if clutched else i.eng_spd_rpm
        assert 0 <= o.eng_trq_dNm <= curve_dNm("eng_full", n_eng) + 2, "R6: engine full load"
        assert drive <= prev_drive + CAL.drive_rate_max_dNm_per_step, "R8: drive torque rate"
        n_isg = i.tm_spd_rpm if clutched else i.eng_spd_rpm  # the speed the ISG really turns
        p = elec_kw(o.tm_trq_dNm, i.tm_spd_rpm) + elec_kw(o.isg_trq_dNm, n_isg)
        moved = abs(elec_kw(o.tm_trq_dNm, i.tm_spd_rpm)) + abs(elec_kw(o.isg_trq_dNm, n_isg))
        lim = ok(Src.BMS_LIM)
        aux = CAL.aux_pwr_hW / 10
        dis = max(i.p_dis_max_hW / 10 - aux, 0.0) if lim else 0.0
        chg = i.p_chg_max_hW / 10 + aux if lim else 0.0
        tol = CAL.bms_pwr_tol_hW / 10 + CAL.bms_pwr_tol_pct / 100 * moved + 0.03
        assert -chg - tol <= p <= dis + tol, "R7: battery power at the ISG's real speed"
        for k in ("tm_trq_dNm", "isg_trq_dNm", "eng_trq_dNm"):
            q, r = getattr(o, k), prop[k]
            assert q == 0 or (abs(q) <= abs(r) and (q > 0) == (r > 0)), f"the layer only takes {k} away"
        prev_drive = max(drive, 0)
        clutch_prev = clutched


def test_a_trimmed_command_is_held_to_the_margin_of_what_it_still_moves():
    """Found by the calibration fuzzer: the battery rule took its margin from the
    proposal (3 % of the power moved). Once regeneration was trimmed to 0, the ISG's
    charge was still judged with the margin of the motor's power that was gone."""
    state = C.create_string_buffer(LIB.vcu_sizeof_safety())
    LIB.vcu_safety_init(state)
    i = RawInputs(valid=SRC_ALL, acc_pedal_pml=0, brk_pedal_pml=0, tm_spd_rpm=1000, eng_spd_rpm=2000,
                  tm_trq_mot_max_dNm=30000, tm_trq_gen_max_dNm=30000, isg_trq_mot_max_dNm=6000,
                  isg_trq_gen_max_dNm=6000, p_dis_max_hW=1500, p_chg_max_hW=142,
                  tm_trq_act_dNm=0, isg_trq_act_dNm=0, eng_trq_act_dNm=0)
    LIB.vcu_safety_rx(state, C.byref(CAL), C.byref(i), C.byref(C.c_uint32(0)))
    # series charging at 2000 rpm (-18.8 kW electric) plus regeneration (-28 kW)
    o = RawOutputs(tm_trq_dNm=-3000, isg_trq_dNm=-1000, eng_trq_dNm=1000, eng_spd_req_rpm=2000, eng_on=1)
    LIB.vcu_safety_tx(state, C.byref(CAL), C.byref(i), C.byref(o))
    p_tm, p_isg = elec_kw(o.tm_trq_dNm, 1000), elec_kw(o.isg_trq_dNm, 2000)
    chg = 14.2 + 3.0  # the BMS allowance plus the auxiliary load it feeds
    tol = 0.5 + 0.03 * (abs(p_tm) + abs(p_isg)) + 0.02
    assert o.tm_trq_dNm == 0, "regeneration goes first"
    assert p_tm + p_isg >= -(chg + tol), f"{p_tm + p_isg:.2f} kW into a battery taking {chg} kW"
    assert o.isg_trq_dNm < 0 and o.eng_trq_dNm <= -o.isg_trq_dNm, "the APU still charges, balanced"


def hook_step(state, proposal: dict, **inputs: int) -> RawOutputs:
    """Both hooks for one step; healthy inputs at 1000 rpm, accelerator released, ideal
    actuators at rest, unless given."""
    fields = dict(valid=SRC_ALL, acc_pedal_pml=0, brk_pedal_pml=0, tm_spd_rpm=1000, eng_spd_rpm=0,
                  tm_trq_mot_max_dNm=20000, tm_trq_gen_max_dNm=20000, isg_trq_mot_max_dNm=6000,
                  isg_trq_gen_max_dNm=6000, p_dis_max_hW=3000, p_chg_max_hW=3000)
    fields.update(inputs)
    i = RawInputs(**fields)
    LIB.vcu_safety_rx(state, C.byref(CAL), C.byref(i), C.byref(C.c_uint32(0)))
    o = RawOutputs(**proposal)
    LIB.vcu_safety_tx(state, C.byref(CAL), C.byref(i), C.byref(o))
    return o


def fresh_state():
    state = C.create_string_buffer(LIB.vcu_sizeof_safety())
    LIB.vcu_safety_init(state)
    return state


OMEGA_1000 = 1000 * math.pi / 30  # rad/s at 1000 rpm


def test_r7_trims_a_drive_motor_drawing_beyond_the_discharge_limit():
    """R7: the BMS allows 10 kW, 3 kW of it for the auxiliary load: 7 kW for the machines.
    150 Nm at 1000 rpm draws 17.5 kW (at 90 %). The drive motor goes first, down to the
    largest torque drawing at most 7 kW: 0.9 x 7000 W / omega."""
    o = hook_step(fresh_state(), {"tm_trq_dNm": 1500}, p_dis_max_hW=100)
    assert o.tm_trq_dNm == math.floor(0.9 * 7000 / OMEGA_1000 * 10)
    assert elec_kw(o.tm_trq_dNm, 1000) <= 7.0
    assert o.fault_flags & Fault.SAFETY_CLAMP


def test_r7_cuts_a_motoring_isg_beyond_the_discharge_limit():
    """R7 with the drive motor idle: the ISG cranking the engine at 1000 rpm with 50 Nm
    draws 5.8 kW against 2 kW allowed (5 kW less the auxiliary load; the margin is 0.5 kW
    + 3 %): the ISG is cut, and the engine it balances gives nothing."""
    o = hook_step(fresh_state(), {"isg_trq_dNm": 500, "eng_on": 1, "eng_spd_req_rpm": 1000}, p_dis_max_hW=50)
    assert o.isg_trq_dNm == 0 and o.eng_trq_dNm == 0 and o.tm_trq_dNm == 0
    assert o.fault_flags & Fault.SAFETY_CLAMP


def test_r7_takes_the_drive_motor_to_zero_before_it_cuts_the_isg():
    """R7, drive motor first: with the ISG alone (11.6 kW) over the 7 kW allowed the
    motor's share is gone (0), and then the ISG is cut too. With the ISG within the
    limit (5.8 kW) the motor keeps the rest: 0.9 x (7000 - 5817) W / omega."""
    o = hook_step(fresh_state(), {"tm_trq_dNm": 1500, "isg_trq_dNm": 1000, "eng_on": 1, "eng_spd_req_rpm": 1000},
                  p_dis_max_hW=100)
    assert o.tm_trq_dNm == 0 and o.isg_trq_dNm == 0
    o = hook_step(fresh_state(), {"tm_trq_dNm": 1500, "isg_trq_dNm": 500, "eng_on": 1, "eng_spd_req_rpm": 1000},
                  p_dis_max_hW=100)
    p_isg_W = round(elec_kw(500, 1000) * 1000)
    assert o.isg_trq_dNm == 500
    assert abs(o.tm_trq_dNm - 0.9 * (7000 - p_isg_W) / OMEGA_1000 * 10) < 1.0
    assert elec_kw(o.tm_trq_dNm, 1000) + elec_kw(o.isg_trq_dNm, 1000) <= 7.0 + 0.5


def test_r7_limits_an_apu_charging_beyond_the_charge_limit_with_the_motor_idle():
    """R7, charge side, no regeneration to take first: the APU at 2000 rpm with the ISG
    absorbing 100 Nm charges 18.8 kW into a battery taking 5 kW (+ 3 kW that the
    auxiliary load uses). The ISG is held to 8 kW of charge, 8000 W / 0.9 / omega, and
    the engine gives way to balance it."""
    o = hook_step(fresh_state(), {"isg_trq_dNm": -1000, "eng_trq_dNm": 1000, "eng_on": 1, "eng_spd_req_rpm": 2000},
                  eng_spd_rpm=2000, p_chg_max_hW=50)
    want = 8000 / 0.9 / (2 * OMEGA_1000) * 10
    assert o.tm_trq_dNm == 0
    assert abs(-o.isg_trq_dNm - want) < 1.0
    assert o.eng_trq_dNm == -o.isg_trq_dNm, "the engine gives no more than the ISG absorbs"


def test_r8_takes_the_rate_excess_from_motor_engine_then_isg_with_the_clutch_closed():
    """R8: torque towards the wheels (motor + engine + ISG when clutched) rises at most
    150 Nm per step from the last step's. 250 Nm proposed from rest is cut to exactly
    150: the drive motor first, then the engine, then the ISG. The next step may rise
    by another 150 Nm, so the same proposal passes."""
    clutched = {"clutch_closed": 1, "eng_on": 1}
    state = fresh_state()
    o = hook_step(state, {**clutched, "tm_trq_dNm": 500, "eng_trq_dNm": 1000, "isg_trq_dNm": 1000},
                  tm_spd_rpm=1500, eng_spd_rpm=1500)
    assert o.clutch_closed
    assert (o.tm_trq_dNm, o.eng_trq_dNm, o.isg_trq_dNm) == (0, 500, 1000)
    o = hook_step(fresh_state(), {**clutched, "eng_trq_dNm": 200, "isg_trq_dNm": 2000},
                  tm_spd_rpm=1500, eng_spd_rpm=1500)
    assert (o.tm_trq_dNm, o.eng_trq_dNm, o.isg_trq_dNm) == (0, 0, 1500)
    o = hook_step(state, {**clutched, "tm_trq_dNm": 500, "eng_trq_dNm": 1000, "isg_trq_dNm": 1000},
                  tm_spd_rpm=1500, eng_spd_rpm=1500, tm_trq_act_dNm=0, eng_trq_act_dNm=500, isg_trq_act_dNm=1000)
    assert (o.tm_trq_dNm, o.eng_trq_dNm, o.isg_trq_dNm) == (500, 1000, 1000)
