"""The safety layer's rules (docs/safety.md), one or more tests each, through the frame
level as a bench sees the controller, and the defects the outside review found: each of
these failed before the fix."""

from __future__ import annotations

import ctypes as C

import pytest
from bench import VEH, Bench

from pyhil.can.codec import FrameCodec
from pyhil.controller import (
    SAFETY_RULES,
    VCU_ERR_ARG,
    VCU_ERR_CALIB,
    VCU_ERR_STATE,
    BindingError,
    EnergyMode,
    Fault,
    Inputs,
    RawCalib,
    RawInputs,
    RawOutputs,
    Vcu,
    WorkMode,
)

BRK_MAX_NM = 6700.0  # brk_trq_max_Nm: shaft-equivalent brake torque at full pedal
FINAL_DRIVE = 5.33


def drive_torque(o: dict) -> float:
    """Torque towards the wheels in the commands (Nm): motor, plus the engine shaft when clutched."""
    t = o["tm_trq_req_dNm"]
    if o["clutch_req"]:
        t += o["eng_trq_req_dNm"] + o["isg_trq_req_dNm"]
    return t


# R1, R2: brake priority; friction at once.


def test_full_throttle_to_full_brake_cuts_drive_torque_and_brakes_in_the_same_task(lib):
    b = Bench(lib, soc=50.0, v=20.0, acc=100.0)
    o = b.step(50)
    assert o["tm_trq_req_dNm"] > 1000, "full throttle at 20 km/h drives hard"
    b.set(acc=0.0, brk=100.0)
    o = b.step(1)
    assert drive_torque(o) <= 0, "no positive drive torque in the task that sees the brake"
    regen_Nm = max(-o["tm_trq_req_dNm"], 0.0)
    assert o["brk_fric_req_daNm"] * 1.0 >= (BRK_MAX_NM - regen_Nm) * FINAL_DRIVE - 10.0, (
        "friction gives the full pedal demand at once (no ramp)")


def test_both_pedals_means_brake(lib):
    b = Bench(lib, soc=50.0, v=30.0, acc=60.0)
    b.step(40)
    b.set(brk=20.0)  # accelerator still at 60 %
    o = b.step(1)
    assert o["faults"] & Fault.PEDAL_BOTH and drive_torque(o) <= 0
    assert o["brk_fric_req_daNm"] + max(-o["tm_trq_req_dNm"], 0) * FINAL_DRIVE >= 0.2 * BRK_MAX_NM * FINAL_DRIVE - 20
    b.set(brk=0.0)
    o = b.step(20)
    assert drive_torque(o) <= 0, "override holds until the accelerator is released"
    b.set(acc=0.0)
    b.step(1)
    b.set(acc=60.0)
    o = b.step(1)
    assert not o["faults"] & Fault.PEDAL_BOTH and 0 < o["tm_trq_req_dNm"] <= 1000


def test_pedal_loss_while_braking_keeps_braking(lib):
    b = Bench(lib, soc=50.0, v=30.0, acc=0.0, brk=40.0)
    o = b.step(20)
    b.drop.add("DRV_Pedal")
    o = b.step(10)
    assert o["faults"] & Fault.PEDAL_LOST and drive_torque(o) <= 0
    assert o["brk_fric_req_daNm"] > 0, "the held brake value keeps braking"


# R3: direction.


def test_rolling_back_with_the_brake_gives_no_reverse_regen(lib):
    """Rolling back at 10 km/h with 30 % brake in CD: the old core commanded -1200 Nm,
    which drives the bus backwards. Braking goes to the friction brakes."""
    b = Bench(lib, soc=50.0, v=10.0, acc=0.0, brk=30.0)
    b.override["TMC_Status"] = {"tm_spd_rpm": -round(VEH.shaft_rpm_from_kmh(10.0))}
    o = b.step(30)
    assert o["energy_mode"] == EnergyMode.CD
    assert o["tm_trq_req_dNm"] >= 0, "no negative torque while rolling backwards"
    assert o["brk_fric_req_daNm"] >= 0.3 * BRK_MAX_NM * FINAL_DRIVE - 10, "friction takes the whole demand"
    assert o["faults"] & Fault.SAFETY_CLAMP


def test_regen_forward_still_works(lib):
    b = Bench(lib, soc=50.0, v=30.0, acc=0.0, brk=20.0)
    o = b.step(30)
    assert o["tm_trq_req_dNm"] < 0 and o["work_mode"] == WorkMode.REGEN_LOW


# R4: engine speed, clutch, the ECU cross-check.


def test_no_engine_torque_until_the_ecu_confirms_its_speed(lib):
    b = Bench(lib, soc=50.0, v=50.0, acc=30.0)
    b.override["ECU_Status"] = {"eng_spd_rpm": 0.0}  # the ECU says the engine stands
    o = b.step(30)
    assert o["eng_trq_req_dNm"] == 0, "no fuel into an engine that is not turning"
    assert o["tm_trq_req_dNm"] > 0, "the motor drives instead"


def test_engine_speed_disagreeing_with_the_shaft_opens_the_clutch(lib):
    b = Bench(lib, soc=50.0, v=50.0, acc=30.0)
    o = b.step(40)
    assert o["clutch_req"] == 1 and o["eng_trq_req_dNm"] > 0
    b.override["ECU_Status"] = {"eng_spd_rpm": 2500.0}  # shaft at 1524 rpm
    o = b.step(9)
    assert not o["faults"] & Fault.ENG_SPEED_IMPLAUSIBLE, "debounced over 100 ms"
    o = b.step(2)
    assert o["faults"] & Fault.ENG_SPEED_IMPLAUSIBLE
    assert o["clutch_req"] == 0 and o["eng_trq_req_dNm"] == 0 and o["eng_on_req"] == 0


def test_clutch_never_closes_below_the_engine_minimum_speed(lib):
    """Wheel speed says 45 km/h (clutch-on threshold passed) but the shaft turns at
    900 rpm (29.5 km/h, below the engine's 1200): speed plausibility aside, the safety
    layer keeps the clutch open."""
    b = Bench(lib, soc=50.0, v=30.0, acc=20.0)
    assert b.step(5)["clutch_req"] == 0
    b.set(v=45.0)
    b.override["TMC_Status"] = {"tm_spd_rpm": 900.0}
    seen = [b.step(1) for _ in range(8)]  # within the speed-plausibility debounce
    assert all(o["clutch_req"] == 0 for o in seen)


# R5: accelerator faults and recovery by the driver.


def test_no_drive_torque_after_init_until_the_accelerator_is_released(lib):
    """A reset mid-drive with the pedal down: no torque until a release."""
    b = Bench(lib, soc=50.0, v=30.0, acc=50.0)
    assert b.step(30)["tm_trq_req_dNm"] > 0
    b.vcu.reset()
    o = b.step(50)
    assert o["tm_trq_req_dNm"] <= 0 and o["faults"] & Fault.DRIVER_RELEASE
    b.set(acc=0.0)
    b.step(1)
    b.set(acc=50.0)
    o = b.step(1)
    assert 0 < o["tm_trq_req_dNm"] <= 1000, "restarts from 0 at the demand rate"


def test_leaving_safe_stop_needs_a_release_and_restarts_from_zero(lib):
    """The old core kept ramping inside safe stop: the first healthy step jumped from 0
    to 1338 Nm in 10 ms."""
    b = Bench(lib, soc=50.0, v=20.0, acc=100.0)
    b.step(50)
    b.set(tm_fault=1)
    o = b.step(30)
    assert o["work_mode"] == WorkMode.SAFE and o["tm_trq_req_dNm"] == 0
    b.set(tm_fault=0)
    o = b.step(30)
    assert o["tm_trq_req_dNm"] == 0, "healthy again, but the accelerator is still down"
    assert o["faults"] & Fault.DRIVER_RELEASE
    b.set(acc=0.0)
    b.step(1)
    b.set(acc=100.0)
    torques = [b.step(1)["tm_trq_req_dNm"] for _ in range(20)]
    steps = [b - a for a, b in zip([0, *torques], torques, strict=False)]
    assert max(steps) <= 1000, "no jump: the demand ramps from 0"


def test_a_toggling_motor_fault_does_not_make_torque_chatter(lib):
    b = Bench(lib, soc=50.0, v=20.0, acc=60.0)
    b.step(50)
    torques = []
    for k in range(60):
        b.set(tm_fault=(k + 1) % 2)
        torques.append(b.step(1)["tm_trq_req_dNm"])
    assert max(torques) == 0, "every fault latches until the driver releases the pedal"


# R6, R7: limits.


def test_bms_limits_lost_means_no_charging_either(lib):
    b = Bench(lib, soc=50.0, v=40.0, acc=0.0, brk=20.0)
    b.step(30)
    b.drop.add("BMS_Limits")
    o = b.step(10)
    assert o["faults"] & Fault.BMS_LIM_LOST
    n = VEH.shaft_rpm_from_kmh(40.0)
    regen_kW = -o["tm_trq_req_dNm"] * n * 3.14159 / 30 / 1e3 * 0.9
    assert regen_kW <= 0.5 + 0.03 * abs(regen_kW), "regeneration into a battery whose limits are unknown"
    assert o["brk_fric_req_daNm"] >= 0.2 * BRK_MAX_NM * FINAL_DRIVE - 20 - max(-o["tm_trq_req_dNm"], 0) * FINAL_DRIVE


def test_motor_torque_within_the_reported_limits(lib):
    b = Bench(lib, soc=50.0, v=20.0, acc=100.0)
    b.step(40)
    b.override["TMC_Limits"] = {"tm_trq_mot_max_dNm": 300.0, "tm_trq_gen_max_dNm": 200.0}
    o = b.step(4)
    assert o["tm_trq_req_dNm"] <= 300.0
    b.set(acc=0.0, brk=30.0)
    o = b.step(2)
    assert o["tm_trq_req_dNm"] >= -200.0


# R8 and torque monitoring.


def test_drive_torque_rate_is_limited_but_braking_is_not(lib):
    """Decoded torques are in Nm: the rate is drive_rate_max_dNm_per_step / 10 per step
    (this compared with 1500 Nm, ten times the rate, before the outside review). Full
    brake after the ramp: drive torque gone in one step, far beyond the rate."""
    rate_Nm = Vcu.default_calib(lib).drive_rate_max_dNm_per_step / 10
    b = Bench(lib, soc=50.0, v=20.0, acc=0.0)
    b.step(5)
    b.set(acc=100.0)
    torques = [drive_torque(b.step(1)) for _ in range(20)]
    assert all(b - a <= rate_Nm + 0.1 for a, b in zip([0, *torques], torques, strict=False))
    assert torques[-1] > 5 * rate_Nm, "it did ramp up"
    b.set(acc=0.0, brk=100.0)
    assert drive_torque(b.step(1)) <= 0, "the fall to braking is not rate-limited"


def test_torque_monitoring_detects_a_motor_that_does_not_follow(lib):
    b = Bench(lib, soc=50.0, v=20.0, acc=40.0)
    b.step(40)
    b.override["TMC_Status"] = {"tm_trq_act_dNm": 1500.0}  # 1500 Nm whatever is asked
    o = b.step(9)
    assert not o["faults"] & Fault.TORQUE_MON
    o = b.step(2)
    assert o["faults"] & Fault.TORQUE_MON and o["work_mode"] == WorkMode.SAFE
    del b.override["TMC_Status"]
    o = b.step(30)
    assert o["tm_trq_req_dNm"] == 0 and o["faults"] & Fault.TORQUE_MON, "latched until the driver releases"
    b.set(acc=0.0)
    b.step(2)
    b.set(acc=40.0)
    o = b.step(5)
    assert not o["faults"] & Fault.TORQUE_MON and o["tm_trq_req_dNm"] > 0


def test_the_safety_layer_is_quiet_in_normal_driving(lib):
    """A drive through CD at moderate demand changes nothing the strategy asked."""
    b = Bench(lib, soc=50.0, v=0.0, acc=0.0)
    b.step(2)
    for k in range(400):
        v = min(60.0, 0.2 * k)
        b.set(v=v, acc=30.0 if k < 300 else 0.0, brk=0.0 if k < 300 else 10.0)
        b.step(1)
    hits = b.vcu.safety_hits()
    assert set(hits) == set(SAFETY_RULES)
    assert hits["brake_priority"] == hits["direction"] == hits["limits"] == hits["battery"] == 0, hits


# Defects of section 2.


@pytest.mark.parametrize(("field", "value"), [("eta_elec_pct", 0), ("eng_spd_min_rpm", 0), ("eng_spd_min_rpm", -5),
                                              ("soc_cs_c01pct", 7000), ("regen_v_full_c01kmh", 100),
                                              ("td_slew_dNm_per_step", 0), ("rx_timeout_cycles", 0),
                                              ("e2e_max_counter_step", 15)])
def test_a_bad_calibration_is_rejected_without_starting(lib, field, value):
    cal = Vcu.default_calib(lib)
    setattr(cal, field, value)
    with pytest.raises(BindingError, match="calibration rejected"):
        Vcu(lib, calib=cal)
    assert lib.vcu_calib_check(C.byref(cal)) == VCU_ERR_CALIB
    assert lib.vcu_calib_problem(C.byref(cal)).decode(), "names the broken rule"
    ctx = C.create_string_buffer(lib.vcu_sizeof_ctx())
    assert lib.vcu_init(ctx, C.byref(cal)) == VCU_ERR_CALIB
    raw_in, raw_out = RawInputs(), RawOutputs()
    assert lib.vcu_step(ctx, C.byref(raw_in), C.byref(raw_out)) == VCU_ERR_STATE, "a refused context runs nothing"
    assert lib.vcu_task_10ms(ctx) == VCU_ERR_STATE


# Each condition of each calibration rule broken on its own (the others hold at the
# default): the check refuses it and names the rule by the field that broke it. The
# safety envelope's bounds (docs/calibration.md, "Safety envelope") are each broken just
# outside.
CALIB_BREAKS = [
    ({"soc_cs_c01pct": 6500}, "soc_cs_c01pct"), ({"soc_cd_c01pct": 10001}, "soc_cd_c01pct"),
    ({"soc_cs_margin_c01pct": 3500}, "soc_cs_margin_c01pct"), ({"v_clutch_off_c01kmh": 4101}, "v_clutch_off_c01kmh + 100"),
    ({"v_clutch_regen_min_c01kmh": 3801}, "v_clutch_regen_min"), ({"eng_spd_max_rpm": 1399}, "eng_spd_min_rpm + 200"),
    ({"pedal_deadband_pml": 20, "pedal_both_pml": 20}, "pedal_deadband_pml < pedal_both_pml"),
    ({"regen_pedal_fade_start_pml": 900}, "regen_pedal_fade"),
    ({"regen_pedal_fade_end_pml": 1001}, "regen_pedal_fade"), ({"regen_trq_max_dNm": -1}, "regen_trq_max_dNm"),
    ({"apu_pwr_min_hW": 0}, "apu_pwr_min_hW"), ({"apu_pwr_min_hW": 451}, "apu_pwr_max_hW"),
    ({"eta_elec_pct": 101}, "eta_elec_pct"), ({"e2e_max_counter_step": 0}, "e2e_max_counter_step"),
    ({"e2e_fault_frames": 0}, "e2e_fault_frames"), ({"rx_timeout_cycles": 1}, "2 <= rx_timeout_cycles"),
    ({"soc_jump_confirm_frames": 0}, "soc_jump_confirm_frames"), ({"spd_plaus_steps": 0}, "spd_plaus_steps"),
    ({"eng_spd_plaus_steps": 0}, "eng_spd_plaus_steps"), ({"trq_mon_steps": 0}, "trq_mon_steps"),
    ({"regen_spd_min_rpm": -1}, "regen_spd_min_rpm"), ({"clutch_hold_min_rpm": 1201}, "clutch_hold_min_rpm"),
    ({"drive_rate_max_dNm_per_step": 0}, "drive_rate"),
    ({"regen_v_min_c01kmh": 40}, "charge_spd_max_c01kmh <= regen_v_min"),
    ({"eng_spd_plaus_rpm": 0}, "eng_spd_plaus_rpm"),
    # the safety envelope, one step outside each bound
    ({"pedal_deadband_pml": 21}, "pedal_deadband_pml <= 20"), ({"pedal_both_pml": 101}, "pedal_both_pml <= 100"),
    ({"drive_rate_max_dNm_per_step": 2001}, "drive_rate_max_dNm_per_step <= 2000"),
    ({"bms_pwr_tol_hW": 21}, "bms_pwr_tol_hW <= 20"), ({"bms_pwr_tol_pct": 11}, "bms_pwr_tol_pct <= 10"),
    ({"aux_pwr_hW": 101}, "aux_pwr_hW <= 100"), ({"trq_mon_tol_dNm": 1001}, "trq_mon_tol_dNm <= 1000"),
    ({"trq_mon_tol_pct": 26}, "trq_mon_tol_pct <= 25"), ({"trq_mon_steps": 26}, "trq_mon_steps <= 25"),
    ({"eng_spd_plaus_rpm": 301}, "eng_spd_plaus_rpm <= 300"),
    ({"eng_spd_plaus_steps": 26}, "eng_spd_plaus_steps <= 25"),
    ({"clutch_hold_min_rpm": 299}, "300 <= clutch_hold_min_rpm"),
    ({"eng_spd_min_rpm": 649}, "eng_spd_min_rpm >="), ({"eng_spd_max_rpm": 2051}, "eng_spd_max_rpm <= full-load map end - 50"),
    ({"brk_trq_max_Nm": 5699}, "brk_trq_max_Nm >= 5700"), ({"rx_timeout_cycles": 6}, "rx_timeout_cycles <= 5"),
    ({"e2e_max_counter_step": 4}, "e2e_max_counter_step <= 3"), ({"e2e_fault_frames": 11}, "e2e_fault_frames <= 10"),
    ({"spd_plaus_steps": 51}, "spd_plaus_steps <= 50"),
    ({"soc_jump_confirm_frames": 51}, "soc_jump_confirm_frames <= 50"),
    ({"regen_spd_min_rpm": 301}, "regen_spd_min_rpm <= 300"),
    # ... and the input checks that could be switched off (outside review: 65535)
    ({"spd_plaus_c01kmh": 1001}, "spd_plaus_c01kmh <= 1000"),
    ({"spd_plaus_c01kmh": 0}, "0 < spd_plaus_c01kmh"),
    ({"soc_jump_max_c01pct": 1001}, "soc_jump_max_c01pct <= 1000"),
    ({"soc_jump_max_c01pct": 0}, "0 < soc_jump_max_c01pct"),
    ({"charge_spd_max_c01kmh": 101}, "charge_spd_max_c01kmh <= 100"),
]


@pytest.mark.parametrize(("change", "named"), CALIB_BREAKS, ids=[next(iter(c)) for c, _ in CALIB_BREAKS])
def test_each_condition_of_the_calibration_check_is_enforced(lib, change, named):
    cal = Vcu.default_calib(lib)
    for field, value in change.items():
        setattr(cal, field, value)
    assert lib.vcu_calib_check(C.byref(cal)) == VCU_ERR_CALIB
    assert named in lib.vcu_calib_problem(C.byref(cal)).decode()


# The edges the check allows (<= and >= rather than < and >), the safety envelope's
# included, in two calibrations: every upper edge at once, every lower edge at once.
CALIB_EDGES_HIGH = {
    "soc_cd_c01pct": 10000, "v_clutch_off_c01kmh": 4100, "v_clutch_regen_min_c01kmh": 3800,
    "regen_pedal_fade_end_pml": 1000, "apu_pwr_min_hW": 450, "eta_elec_pct": 100, "charge_spd_max_c01kmh": 100,
    "clutch_hold_min_rpm": 1200,  # = eng_spd_min_rpm
    # the safety envelope
    "pedal_deadband_pml": 20, "pedal_both_pml": 100, "drive_rate_max_dNm_per_step": 2000, "bms_pwr_tol_hW": 20,
    "bms_pwr_tol_pct": 10, "aux_pwr_hW": 100, "trq_mon_tol_dNm": 1000, "trq_mon_tol_pct": 25, "trq_mon_steps": 25,
    "eng_spd_plaus_rpm": 300, "eng_spd_plaus_steps": 25, "eng_spd_max_rpm": 2050, "rx_timeout_cycles": 5,
    "e2e_max_counter_step": 3, "e2e_fault_frames": 10, "spd_plaus_steps": 50, "soc_jump_confirm_frames": 50,
    "regen_spd_min_rpm": 300,
    "spd_plaus_c01kmh": 1000,
    "soc_jump_max_c01pct": 1000,
}
CALIB_EDGES_LOW = {
    "regen_trq_max_dNm": 0, "eta_elec_pct": 50, "drive_rate_max_dNm_per_step": 1, "eng_spd_plaus_rpm": 1,
    "rx_timeout_cycles": 2, "e2e_max_counter_step": 1, "e2e_fault_frames": 1, "soc_jump_confirm_frames": 1,
    "spd_plaus_steps": 1, "eng_spd_plaus_steps": 1, "trq_mon_steps": 1, "regen_spd_min_rpm": 0,
    "pedal_deadband_pml": 0, "bms_pwr_tol_hW": 0, "bms_pwr_tol_pct": 0, "aux_pwr_hW": 0, "trq_mon_tol_dNm": 0,
    "trq_mon_tol_pct": 0,
    # the safety envelope: the engine full-load map starts at 650 rpm
    "eng_spd_min_rpm": 650, "clutch_hold_min_rpm": 300, "brk_trq_max_Nm": 5700,
    "spd_plaus_c01kmh": 1, "soc_jump_max_c01pct": 1,
}


@pytest.mark.parametrize("edges", [CALIB_EDGES_HIGH, CALIB_EDGES_LOW], ids=["upper", "lower"])
def test_the_calibration_check_accepts_its_boundaries(lib, edges):
    """Every allowed edge at once passes; the safety envelope's edges are those of
    docs/calibration.md, and CALIB_BREAKS refuses one step beyond each."""
    cal = Vcu.default_calib(lib)
    for field, value in edges.items():
        setattr(cal, field, value)
    assert lib.vcu_calib_problem(C.byref(cal)) == b"" and lib.vcu_calib_check(C.byref(cal)) == 0


def _clutch_on_rpm(kmh_c01: int) -> int:
    return kmh_c01 * 30470 // 100000  # the shaft at that speed (VCU_MAP_RPM_PER_KMH_X1000)


@pytest.mark.parametrize(
    "change",
    # 42.14 km/h: the shaft at 1284.006 rpm, just above the whole rpm (a divisor one off
    # rounds it down: a mutation sweep)
    [{"eng_spd_min_rpm": 1300}, {"eng_spd_min_rpm": 650, "v_clutch_on_c01kmh": 4214}],
    ids=["from the engine's minimum", "from the clutch-on speed"],
)
def test_the_clutch_keeps_a_window_to_close_in(lib, change):
    """The clutch closes from eng_spd_min_rpm and the shaft speed at v_clutch_on_c01kmh
    up to 100 rpm below eng_spd_max_rpm (outside review: at 1350 rpm, accepted, it
    never closed, and a CS cruise burned 12 % more fuel in series mode). The window's
    width is at least that band: 200 rpm between the larger of the two and the
    maximum passes, one rpm less is refused."""
    cal = Vcu.default_calib(lib)
    for field, value in change.items():
        setattr(cal, field, value)
    lowest = max(cal.eng_spd_min_rpm, _clutch_on_rpm(cal.v_clutch_on_c01kmh))
    cal.eng_spd_max_rpm = lowest + 200
    assert lib.vcu_calib_problem(C.byref(cal)) == b""
    cal.eng_spd_max_rpm = lowest + 199
    assert lib.vcu_calib_check(C.byref(cal)) == VCU_ERR_CALIB
    problem = lib.vcu_calib_problem(C.byref(cal)).decode()
    assert ("v_clutch_on" if "v_clutch_on_c01kmh" in change else "eng_spd_min_rpm + 200") in problem, problem


# Review F4: each calibration passed the check and switched a rule off (measured there).
REVIEW_F4_CALIBRATIONS = [
    {"pedal_deadband_pml": 998, "pedal_both_pml": 999},  # R1 off: full throttle with the brake at 99.8 %
    {"drive_rate_max_dNm_per_step": 32767},  # R8 off: 0 to 1297 Nm in one step
    {"eng_spd_min_rpm": 1, "clutch_hold_min_rpm": 0},  # R4 off: clutch closed, engine fuelled at 5 rpm
    {"aux_pwr_hW": 65535},  # R7 off: 127 kW of regeneration with a charge limit of 0
    {"bms_pwr_tol_hW": 65535}, {"bms_pwr_tol_pct": 100},  # R7 off: 163 kW drawn with a discharge limit of 0
    {"brk_trq_max_Nm": 1},  # R2 off: full pedal, no friction
    {"trq_mon_tol_dNm": 65535}, {"trq_mon_tol_pct": 100}, {"trq_mon_steps": 255},  # torque monitoring off
    {"eng_spd_plaus_rpm": 65535},  # R4b off
    {"rx_timeout_cycles": 255},  # pedal loss found after 2.55 s
    {"e2e_max_counter_step": 14},  # every alive-counter step but 0 and 15 accepted
    # the second outside review: input checks switched off
    {"spd_plaus_c01kmh": 65535},  # wheel versus motor speed never implausible
    {"soc_jump_max_c01pct": 65535},  # any SoC step taken
    {"charge_spd_max_c01kmh": 60000, "regen_v_min_c01kmh": 60000, "regen_v_full_c01kmh": 60001},  # charge at 600 km/h
]


@pytest.mark.parametrize("change", REVIEW_F4_CALIBRATIONS, ids=[next(iter(c)) for c in REVIEW_F4_CALIBRATIONS])
def test_a_calibration_that_switches_a_rule_off_is_refused(lib, change):
    cal = Vcu.default_calib(lib)
    for field, value in change.items():
        setattr(cal, field, value)
    with pytest.raises(BindingError, match="calibration rejected"):
        Vcu(lib, calib=cal)
    assert any(field in lib.vcu_calib_problem(C.byref(cal)).decode() for field in change)


def test_default_calibration_passes_its_check(lib):
    cal = Vcu.default_calib(lib)
    assert lib.vcu_calib_check(C.byref(cal)) == 0 and lib.vcu_calib_problem(C.byref(cal)) == b""


ROLLING_BACK = {"valid": 0x1FF, "tm_spd_rpm": -305, "veh_spd_c01kmh": 1000, "soc_c01pct": 5000,
                "brk_pedal_pml": 300, "tm_trq_mot_max_dNm": 30000, "tm_trq_gen_max_dNm": 30000,
                "isg_trq_mot_max_dNm": 6000, "isg_trq_gen_max_dNm": 6000, "p_dis_max_hW": 3000,
                "p_chg_max_hW": 3000}


def test_a_change_to_the_callers_calibration_after_init_is_not_used(lib):
    """Review F5: vcu_init checked the calibration, then kept a pointer to the caller's
    memory, so a later write there (a RAM calibration, an XCP write, a stray pointer) ran
    unchecked: regen_spd_min_rpm = -32768 gave -1200 Nm rolling backwards (R3). The
    context keeps its own checked copy; a new calibration goes through vcu_init."""
    v = Vcu(lib)
    rolling_back = [v.step_raw(RawInputs(**ROLLING_BACK)).tm_trq_dNm for _ in range(4)]
    assert rolling_back == [0] * 4, "R3: no regenerative torque rolling backwards"
    v.calib.regen_spd_min_rpm = -32768
    assert lib.vcu_calib_check(C.byref(v.calib)) == VCU_ERR_CALIB
    after = [v.step_raw(RawInputs(**ROLLING_BACK)).tm_trq_dNm for _ in range(4)]
    assert after == [0] * 4, "the caller's changed struct is not what the core runs on"
    with pytest.raises(BindingError, match="regen_spd_min_rpm"):
        v.reset()  # the only way in for a new calibration: vcu_init and its check


def test_a_new_calibration_takes_effect_only_through_vcu_init(lib):
    """The context runs on the copy vcu_init checked: a valid change of the caller's
    struct (here the brake torque at full pedal) acts after reset() and not before."""
    v = Vcu(lib)
    braking = dict(ROLLING_BACK, tm_spd_rpm=0, veh_spd_c01kmh=0, brk_pedal_pml=1000)
    friction = v.step_raw(RawInputs(**braking)).brk_fric_daNm
    assert friction == 6700 * 10 * 533 // 10000
    v.calib.brk_trq_max_Nm = 6000
    assert v.step_raw(RawInputs(**braking)).brk_fric_daNm == friction
    v.reset()
    assert v.step_raw(RawInputs(**braking)).brk_fric_daNm == 6000 * 10 * 533 // 10000


def test_public_functions_check_their_arguments(lib):
    ctx = C.create_string_buffer(lib.vcu_sizeof_ctx())
    assert lib.vcu_init(None, None) == VCU_ERR_ARG
    assert lib.vcu_init(ctx, None) == 0
    assert lib.vcu_step(ctx, None, None) == VCU_ERR_ARG
    assert lib.vcu_rx_frame(None, 0x110, b"\0" * 5, 5) == VCU_ERR_ARG
    assert lib.vcu_task_10ms(None) == VCU_ERR_ARG
    assert lib.vcu_tx_pop(ctx, None) == VCU_ERR_ARG
    assert lib.vcu_calib_check(None) == VCU_ERR_ARG
    assert lib.vcu_tick_missed(None, 1) == VCU_ERR_ARG


def test_alive_counter_resynchronises_after_a_timeout(lib):
    """A sender's counter moves on while its frames are lost; after the timeout a new
    sequence starts: the first frame is its reference (not a bad frame), the next one
    in sequence is taken (the first was counted bad and the count started again at the
    third; now a reference is taken on purpose, outside review: a frozen sender
    repeating slowly was taken at each repeat)."""
    b = Bench(lib)
    b.step(20)
    b.drop.add("TMC_Status")
    o = b.step(8)
    assert o["faults"] & Fault.TM_LOST
    b.drop.discard("TMC_Status")
    before = b.vcu.rx_stats()["bad_e2e"]
    b.step(1)
    assert b.vcu.last_outputs().fault_flags & Fault.TM_LOST, "the reference is not yet taken"
    b.step(1)
    assert b.vcu.rx_stats()["bad_e2e"] == before, "neither frame after the loss is a bad one"
    assert not b.vcu.last_outputs().fault_flags & Fault.TM_LOST


def test_charge_event_needs_a_fresh_rising_edge_at_standstill(lib):
    b = Bench(lib, soc=50.0, v=30.0, acc=10.0)
    b.step(10)
    b.override["DRV_Pedal"] = {"charge_event": 1}
    o = b.step(5)
    assert o["energy_mode"] == EnergyMode.CD, "no charge at 30 km/h"
    b.set(v=0.0, acc=0.0, soc=90.0)
    o = b.step(30)
    assert o["energy_mode"] == EnergyMode.CD, "a level held since moving is not an edge"
    b.override["DRV_Pedal"] = {"charge_event": 0}
    b.step(1)
    b.drop.add("DRV_Pedal")
    b.override["DRV_Pedal"] = {"charge_event": 1}
    o = b.step(10)
    assert o["energy_mode"] == EnergyMode.CD, "nothing from a stale pedal frame"
    b.drop.discard("DRV_Pedal")
    o = b.step(2)  # the first pedal frame after the silence is the counter's reference
    assert o["energy_mode"] == EnergyMode.EV, "a fresh rising edge at standstill: EV again at 90 %"


def test_speed_plausibility_is_not_cleared_by_one_agreeing_sample(lib):
    b = Bench(lib, soc=50.0, v=50.0, acc=20.0)
    b.step(10)
    for _k in range(12):  # 2 disagreeing samples, 1 agreeing, over and over
        for bad in (True, True, False):
            if bad:
                b.override["CHS_Speed"] = {"veh_spd_c01kmh": 80.0}
            else:
                b.override.pop("CHS_Speed", None)
            o = b.step(1)
    assert o["faults"] & Fault.SPEED_IMPLAUSIBLE, "mostly disagreeing: implausible"


def test_status_frame_carries_the_whole_demand_and_all_flags(lib):
    codec = FrameCodec()
    b = Bench(lib, soc=50.0, v=30.0, acc=0.0, brk=100.0)
    status = {}
    for _ in range(20):
        status.update(b.step(1))
    assert status["td_Nm"] == pytest.approx(-6700, abs=1), "the demand field holds -6700 Nm"
    assert "rx_unknown_frames" in status and "safety_clamps" in status
    b.vcu.reset()
    for _ in range(10):
        for fid, data in b.vcu.task_10ms():
            if fid == 0x300:
                flags = int(codec.decode(fid, data)["fault_flags"])
                assert flags & Fault.DRIVER_RELEASE, "bits above 15 reach the bus"


def test_missed_ticks_age_the_timeouts(lib):
    b = Bench(lib)
    b.step(20)
    assert b.vcu.tick_missed(5) == 0
    b.vcu.task_10ms()  # no frames in between: 60 ms without TMC_Status
    assert b.vcu.last_outputs().fault_flags & Fault.TM_LOST


def test_signal_level_inputs_at_extremes_stay_within_limits(vcu):
    """Negative speeds, full pedals, both limits at their extremes: commands in range."""
    for tm_rpm in (-3000.0, -40.0, 0.0, 40.0, 3000.0):
        for acc, brk in ((100.0, 0.0), (0.0, 100.0), (100.0, 100.0)):
            o = vcu.step(Inputs(soc_pct=40.0, veh_spd_kmh=abs(tm_rpm) / 30.47, tm_spd_rpm=tm_rpm,
                                acc_pedal_pct=acc, brk_pedal_pct=brk))
            if brk > 0:
                assert o.tm_trq_Nm <= 0 and (not o.clutch_closed or o.eng_trq_Nm == 0)
            if o.tm_trq_Nm < 0:
                assert tm_rpm > 30
            assert not (o.clutch_closed and tm_rpm < 500)


def test_rx_frame_reports_rejections(lib):
    v = Vcu(lib)
    assert lib.vcu_rx_frame(v._ctx, 0x7FF, b"\0" * 8, 8) == -4
    assert lib.vcu_rx_frame(v._ctx, 0x110, b"\0" * 2, 2) == -4
    codec = FrameCodec()
    fid, data = codec.encode("DRV_Pedal", {})
    assert lib.vcu_rx_frame(v._ctx, fid, data, len(data)) == -4, "a sender's first frame: the reference"
    fid, data = codec.encode("DRV_Pedal", {})
    assert lib.vcu_rx_frame(v._ctx, fid, data, len(data)) == 0
    assert v.rx_stats()["bad_e2e"] == 0


def test_raw_calib_mirror_matches(lib):
    assert C.sizeof(RawCalib) == lib.vcu_sizeof_calib()


def test_motor_pushing_forward_while_rolling_back_respects_the_charge_limit(lib):
    """Found by the frame fuzzer: rolling backwards with the accelerator pressed, the
    motor's positive torque at negative speed generates; the battery rule trimmed only
    negative torque, so the charge went past BMS_Limits."""
    b = Bench(lib, soc=50.0, v=10.0, acc=0.0)
    b.step(3)
    b.override["TMC_Status"] = {"tm_spd_rpm": -round(VEH.shaft_rpm_from_kmh(10.0))}
    b.override["BMS_Limits"] = {"p_dis_max_hW": 150.0, "p_chg_max_hW": 1.0}  # 1 kW charge allowed
    b.set(acc=100.0)
    o = b.step(30)
    n = -VEH.shaft_rpm_from_kmh(10.0)
    p_kW = o["tm_trq_req_dNm"] * n * 3.14159 / 30 / 1e3 * 0.9  # generating: negative
    assert o["tm_trq_req_dNm"] > 0, "it still pushes forward"
    assert p_kW >= -(1.0 + 3.0) - 0.5 - 0.03 * abs(p_kW), "charge within the limit plus the auxiliary load"
