"""The safety layer's hooks at the exact edges of its rules: the cases that `make
mutation` showed untested in vcu_safety.c (docs/mutation.md names each mutant). Each
expectation comes from the rule as docs/safety.md states it, with the numbers worked
out here by hand (electric power = torque x speed, divided by the efficiency when
motoring, multiplied when generating)."""

from __future__ import annotations

import ctypes as C
import math

import pytest

from pyhil.controller import SAFETY_RULES, SRC_ALL, Fault, RawInputs, RawOutputs, Src, Vcu, load_library

LIB = load_library()
LIB.vcu_test_safety_hits.argtypes = [C.c_void_p, C.POINTER(C.c_uint32), C.c_uint32]
LIB.vcu_test_safety_hits.restype = C.c_uint32
CAL = Vcu.default_calib(LIB)
ETA = CAL.eta_elec_pct / 100
AUX_W = CAL.aux_pwr_hW * 100
TOL_W = CAL.bms_pwr_tol_hW * 100


def mech_w(trq_dNm: int, rpm: int) -> float:
    return trq_dNm / 10 * rpm * math.pi / 30


def elec_w(trq_dNm: int, rpm: int) -> float:
    m = mech_w(trq_dNm, rpm)
    return m / ETA if m > 0 else m * ETA


class Layer:
    """The two hooks on one state, as vcu_step calls them: rx, then tx on a proposal."""

    def __init__(self, fill: int = 0) -> None:
        self.state = C.create_string_buffer(bytes([fill]) * LIB.vcu_sizeof_safety())
        LIB.vcu_safety_init(self.state)
        self.faults = 0

    def rx(self, **inp: int) -> int:
        f = C.c_uint32(0)
        self.inp = healthy(**inp)
        acc = LIB.vcu_safety_rx(self.state, C.byref(CAL), C.byref(self.inp), C.byref(f))
        self.faults = f.value
        return acc

    def tx(self, **prop: int) -> RawOutputs:
        """The layer on a proposal. Every rule repairs what it is about by itself: the
        final check's fallback (all torque off) must never be what makes the command
        safe in these cases, so its hit count may not move."""
        before = self.hits()["fallback"]
        o = RawOutputs(**prop)
        LIB.vcu_safety_tx(self.state, C.byref(CAL), C.byref(self.inp), C.byref(o))
        assert self.hits()["fallback"] == before, "the final check had to step in"
        return o

    def hits(self) -> dict[str, int]:
        buf = (C.c_uint32 * len(SAFETY_RULES))()
        n = LIB.vcu_test_safety_hits(self.state, buf, len(SAFETY_RULES))
        return {SAFETY_RULES[i]: int(buf[i]) for i in range(n)}

    def step(self, inp: dict, prop: dict) -> RawOutputs:
        self.rx(**inp)
        return self.tx(**prop)


def healthy(**kw: int) -> RawInputs:
    """Every source fresh, generous limits, rolling forward at 1000 rpm, pedals up."""
    base = dict(valid=SRC_ALL, acc_pedal_pml=0, brk_pedal_pml=0, tm_spd_rpm=1000, eng_spd_rpm=0,
                tm_trq_mot_max_dNm=30000, tm_trq_gen_max_dNm=30000, isg_trq_mot_max_dNm=6000,
                isg_trq_gen_max_dNm=6000, p_dis_max_hW=3000, p_chg_max_hW=3000)
    base.update(kw)
    return RawInputs(**base)


def released_layer(**inp: int) -> Layer:
    """A layer that has seen the accelerator released with everything healthy."""
    s = Layer()
    s.step(dict(inp, acc_pedal_pml=0), {})
    return s


# R5: the driver's release and the latches.


def test_init_on_dirty_memory_behaves_as_on_clean_memory():
    """A warm reset on an MCU does not clear RAM: vcu_safety_init must set every field
    (mutant: the zeroing statement deleted)."""
    runs = []
    for fill in (0x00, 0xA5, 0xFF):
        s = Layer(fill)
        outs = []
        for acc in (0, 300, 300, 300):
            o = s.step({"acc_pedal_pml": acc}, {"tm_trq_dNm": 800})
            outs.append((o.tm_trq_dNm, o.brk_fric_daNm, o.fault_flags))
        runs.append(outs)
    assert runs[0] == runs[1] == runs[2]
    assert runs[0][0][2] & Fault.DRIVER_RELEASE == 0 and runs[0][1][0] == 800


def test_an_accelerator_exactly_at_the_deadband_counts_as_released():
    """released = acc <= pedal_deadband_pml (mutant: < )."""
    s = Layer()
    s.rx(acc_pedal_pml=CAL.pedal_deadband_pml)
    assert s.tx(tm_trq_dNm=500).tm_trq_dNm == 500, "the release at the deadband was seen"
    t = Layer()
    t.rx(acc_pedal_pml=CAL.pedal_deadband_pml + 1)
    assert t.tx(tm_trq_dNm=500).tm_trq_dNm == 0, "just above it is not a release"


def test_both_pedals_exactly_at_the_threshold_is_no_override():
    """The override needs both pedals above pedal_both_pml (mutants: > -> >= on either)."""
    for acc, brk, override in ((50, 50, False), (51, 50, False), (50, 51, False), (51, 51, True)):
        s = released_layer()
        s.rx(acc_pedal_pml=acc, brk_pedal_pml=brk)
        assert bool(s.faults & Fault.PEDAL_BOTH) == override, (acc, brk)


def test_a_lost_pedal_frame_keeps_the_last_fresh_values():
    """Fields of a lost source are stale: the layer keeps the brake and the accelerator
    state of the last fresh frame (mutant: the pedal block run on a lost frame)."""
    s = released_layer()
    s.rx(valid=SRC_ALL & ~Src.PEDAL, acc_pedal_pml=1023, brk_pedal_pml=1000)
    assert s.faults & (Fault.ACC_RANGE | Fault.PEDAL_BOTH) == 0, "no fault from a stale image"
    o = s.tx(tm_trq_dNm=-500)
    assert o.brk_fric_daNm == 0, "the last fresh brake value was 0"


# R7: the trimmed torque is the one whose electric power fills the room exactly.


def trq_for_w(p_w: float, rpm: int) -> float:
    """Shaft torque (dNm) for a mechanical power at a speed."""
    return p_w / (rpm * math.pi / 30) * 10


def test_discharge_trim_fills_the_room_left_by_a_motoring_isg():
    """Drive motor over the discharge limit while the ISG cranks the APU (motoring,
    clutch open): the motor keeps exactly dis - P_isg, P_isg = mech / eta."""
    s = released_layer(tm_spd_rpm=2000, p_dis_max_hW=400)
    s.rx(tm_spd_rpm=2000, p_dis_max_hW=400)
    o = s.tx(tm_trq_dNm=1500, isg_trq_dNm=500, eng_spd_req_rpm=1000, eng_on=1)
    dis = 40000 - AUX_W
    room = dis - mech_w(500, 1000) / ETA
    assert o.isg_trq_dNm == 500, "the cranking ISG keeps its torque: the motor gives way"
    assert o.tm_trq_dNm == pytest.approx(trq_for_w(room * ETA, 2000), abs=2)


def test_discharge_over_with_the_motor_at_rest_cuts_a_motoring_isg():
    """Nothing left to take from the drive motor (it regenerates): a motoring ISG whose
    draw alone passes the limit is cut to 0."""
    s = released_layer(tm_spd_rpm=2000, p_dis_max_hW=60)
    s.rx(tm_spd_rpm=2000, p_dis_max_hW=60)
    o = s.tx(tm_trq_dNm=-100, isg_trq_dNm=600, eng_spd_req_rpm=1500, eng_on=1)
    assert o.isg_trq_dNm == 0 and o.tm_trq_dNm == -100


def test_charge_trim_fills_the_room_left_by_a_generating_isg():
    """Regeneration over the charge limit while the APU charges: the motor keeps exactly
    chg - |P_isg|, P_isg = mech x eta when generating; it brakes with friction for the rest."""
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=2000, p_chg_max_hW=400)
    s.rx(tm_spd_rpm=1500, eng_spd_rpm=2000, p_chg_max_hW=400, brk_pedal_pml=300)
    o = s.tx(tm_trq_dNm=-6000, isg_trq_dNm=-800, eng_trq_dNm=800, eng_spd_req_rpm=2000, eng_on=1)
    chg = 40000 + AUX_W
    room = chg + mech_w(-800, 2000) * ETA
    assert o.isg_trq_dNm == -800 and o.eng_trq_dNm == 800, "the APU keeps charging"
    assert o.tm_trq_dNm == pytest.approx(-trq_for_w(room / ETA, 1500), abs=2)


def test_the_battery_margin_is_absolute_plus_a_share_of_the_power_moved():
    """Just inside 0.5 kW + 3 % of the power moved nothing changes; just outside, the
    rule trims to the limit itself."""
    rpm, p_dis_hW = 2000, 1100
    dis = p_dis_hW * 100 - AUX_W
    edge_w = (dis + TOL_W) / (1 - CAL.bms_pwr_tol_pct / 100)  # p = dis + 500 W + 3 % of p
    edge_dNm = trq_for_w(edge_w * ETA, rpm)
    for want, trimmed in ((math.floor(edge_dNm) - 2, False), (math.ceil(edge_dNm) + 2, True)):
        s = released_layer(tm_spd_rpm=rpm, p_dis_max_hW=p_dis_hW)
        for ramp in (1400, 2800, 4200):  # within R8's rate, below the limit
            s.step({"tm_spd_rpm": rpm, "p_dis_max_hW": p_dis_hW}, {"tm_trq_dNm": ramp})
        s.rx(tm_spd_rpm=rpm, p_dis_max_hW=p_dis_hW)
        o = s.tx(tm_trq_dNm=want)
        expect = trq_for_w(dis * ETA, rpm) if trimmed else want
        assert o.tm_trq_dNm == pytest.approx(expect, abs=2), (want, trimmed)


# Torque monitoring: the envelope of the last three commands +- (50 Nm + 10 %), an
# up/down counter of trq_mon_steps.


def monitor_run(cmds: list[int], act: int, steps: int, layer: Layer | None = None) -> list[bool]:
    """Command the drive motor in a cycle of `cmds`, the motor reporting `act`; the
    TORQUE_MON flag after each step."""
    s = layer or released_layer()
    flags = []
    for k in range(steps):
        s.rx(tm_trq_act_dNm=act)
        o = s.tx(tm_trq_dNm=cmds[k % len(cmds)])
        flags.append(bool(o.fault_flags & Fault.TORQUE_MON))
    return flags


def test_torque_monitoring_tolerance_edges():
    """The span is that of the last three commands (not two, not one), widened by the
    tolerance, taken on the larger magnitude; the edge itself agrees."""
    cmds = [1000, 2000, 3000]
    tol = CAL.trq_mon_tol_dNm + 3000 * CAL.trq_mon_tol_pct // 100
    n = CAL.trq_mon_steps
    # warm up the history so the envelope holds the three commands from the start
    for act, fault in ((1000 - tol, False), (1000 - tol - 1, True), (3000 + tol, False), (3000 + tol + 1, True)):
        s = released_layer()
        for c in cmds:
            s.step({"tm_trq_act_dNm": c}, {"tm_trq_dNm": c})
        flags = monitor_run(cmds, act, 3 * n, s)
        assert any(flags) == fault, (act, fault)


@pytest.mark.parametrize("machine", ["tm", "isg", "eng"])
def test_torque_monitoring_detects_in_exactly_its_steps_and_recovers_in_three_times_as_long(machine):
    """Detection after trq_mon_steps deviating steps, not one earlier; the count (3 up
    per deviating step, 1 down per agreeing one) is capped there, so after a long
    deviation it takes 3 * trq_mon_steps agreeing steps before the fault can clear (with
    the accelerator released), for each machine."""
    n = CAL.trq_mon_steps
    s = released_layer()
    for _ in range(3):
        s.step({}, {})
    flags = []
    for _ in range(3 * n):  # the machine reports 200 Nm it was never asked for
        s.rx(**{f"{machine}_trq_act_dNm": 2000})
        flags.append(bool(s.tx().fault_flags & Fault.TORQUE_MON))
    assert flags.index(True) == n - 1, "detected at the n-th deviating step"
    back = []
    for k in range(4 * n):  # the driver presses once, then releases
        s.rx(acc_pedal_pml=300 if k == 0 else 0)
        back.append(bool(s.tx().fault_flags & Fault.TORQUE_MON))
    assert back.index(False) == 3 * n - 1, "cleared once the count is back at 0"


@pytest.mark.parametrize(
    ("pattern", "within"), [((True, False), 3), ((True, False, False), 9), ((True,) * 2 + (False,) * 8, None)]
)
def test_torque_monitoring_catches_a_deviation_present_part_of_the_time(pattern, within):
    """A motor wildly off every other step (or every third) is TORQUE_MON within 3
    (9) times the steps a constant deviation takes; a count of +1 and -1 never found
    the first (outside review: 20 s at +2000 Nm every other step, no fault). Off in 2
    steps of 10 is below the quarter the count accumulates and is not found (docs/safety.md)."""
    n = CAL.trq_mon_steps
    s = released_layer()
    for _ in range(3):
        s.step({}, {})
    flags = []
    for k in range(30 * n):
        s.rx(tm_trq_act_dNm=20000 if pattern[k % len(pattern)] else 0)
        flags.append(bool(s.tx().fault_flags & Fault.TORQUE_MON))
    if within is None:
        assert not any(flags)
    else:
        assert any(flags) and flags.index(True) < within * n


def test_torque_monitoring_envelope_follows_the_newest_command():
    """A ramp down (up): the newest command is the envelope's low (high) end, and an
    actual right at it minus (plus) the tolerance agrees at every step."""
    for sign in (-1, 1):
        s = released_layer()
        cmds = [3000 + sign * 100 * k for k in range(30)] if sign > 0 else [5000 - 100 * k for k in range(30)]
        hist: list[int] = []
        for k, c in enumerate(cmds):
            if len(hist) == 3:
                lo, hi = min(hist), max(hist)
                tol = CAL.trq_mon_tol_dNm + max(abs(lo), abs(hi)) * CAL.trq_mon_tol_pct // 100
                act = hi + tol if sign > 0 else lo - tol
            else:
                act = c
            s.rx(tm_trq_act_dNm=act)
            o = s.tx(tm_trq_dNm=c)
            assert o.fault_flags & Fault.TORQUE_MON == 0, (sign, k)
            hist = [o.tm_trq_dNm, *hist][:3]
        assert hist[0] == cmds[-1], "the ramp passed unclamped at its end"


@pytest.mark.parametrize("machine", ["tm", "isg", "eng"])
def test_each_machine_has_its_own_torque_monitor(machine):
    """One machine deviating, the other two agreeing: detected in trq_mon_steps, so the
    agreeing ones do not count the deviating one down."""
    s = released_layer()
    flags = []
    for _ in range(2 * CAL.trq_mon_steps):
        s.rx(**{f"{machine}_trq_act_dNm": 2000})
        flags.append(bool(s.tx().fault_flags & Fault.TORQUE_MON))
    assert flags.index(True) == CAL.trq_mon_steps - 1


# R4b: the ECU's engine speed against the shaft while the clutch is closed.


def clutched(eng_offsets: list[int], shaft: int = 1500) -> list[bool]:
    """Clutch closed from the first step; the ECU reports shaft + offset (cycled over
    40 steps); the ENG_SPEED_IMPLAUSIBLE flag after each step."""
    s = released_layer(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
    flags = []
    for k in range(40):
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft + eng_offsets[k % len(eng_offsets)])
        o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=shaft)
        flags.append(bool(o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE))
    return flags


def test_engine_speed_check_starts_three_steps_after_the_clutch_closes():
    """docs/safety.md: compared once the clutch has been closed 3 steps, debounced over
    eng_spd_plaus_steps: a disagreeing ECU is found 130 ms after the clutch closes."""
    flags = clutched([CAL.eng_spd_plaus_rpm + 1])
    assert flags.index(True) == 3 + CAL.eng_spd_plaus_steps - 1


def test_engine_speed_check_edge_and_up_down_counter():
    """A difference of exactly eng_spd_plaus_rpm agrees; a disagreement every other
    step adds up (3 up, 1 down), one in four does not (the count goes down on agreeing
    steps)."""
    assert not any(clutched([CAL.eng_spd_plaus_rpm]))
    assert not any(clutched([-CAL.eng_spd_plaus_rpm]))
    assert any(clutched([CAL.eng_spd_plaus_rpm + 1, 0]))
    assert not any(clutched([CAL.eng_spd_plaus_rpm + 1, 0, 0, 0]))
    assert any(clutched([-CAL.eng_spd_plaus_rpm - 1]))


def test_engine_speed_counter_returns_to_zero():
    """One disagreeing step, one agreeing, then nine disagreeing: the count is 9, short
    of the 10 that detect (a counter that stopped at 1 would detect)."""
    d = CAL.eng_spd_plaus_rpm + 1
    offsets = [0, 0, 0, d, 0] + [d] * (CAL.eng_spd_plaus_steps - 1) + [0] * 40
    assert not any(clutched(offsets))


def test_engine_speed_fault_recovers_only_after_a_release_and_rearms_fully():
    """ENG_SPEED_IMPLAUSIBLE opens the clutch; it stays set while the accelerator is
    pressed, clears on the release, and the next disagreement takes the full 13 steps
    to be found again (the counter was cleared with the fault)."""
    shaft, d = 1500, CAL.eng_spd_plaus_rpm + 1
    s = released_layer(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
    flags = []
    for _ in range(20):
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft + d, acc_pedal_pml=300)
        o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=shaft)
        flags.append(bool(o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE))
    assert flags.index(True) == 12 and all(flags[12:]) and o.clutch_closed == 0
    for _ in range(5):  # pressed: the fault holds, though nothing is compared
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft, acc_pedal_pml=300)
        assert s.tx().fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE
    s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
    assert s.tx().fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE == 0, "released: cleared"
    again = []
    for _ in range(20):
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft + d)
        o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=shaft)
        again.append(bool(o.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE))
    assert again.index(True) == 12


# Safe stop, brake priority and the engine side: exact commands.

APU = dict(eng_on=1, eng_spd_req_rpm=1800, eng_trq_dNm=900, isg_trq_dNm=-900)  # series, clutch open


def test_safe_stop_commands_exactly_nothing():
    """docs/safety.md R5: every torque 0, engine off (no speed request), clutch open,
    work mode SAFE, no series sub-mode."""
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800, valid=SRC_ALL & ~Src.BMS)
    o = s.tx(tm_trq_dNm=-400, work_mode=3, series_sub=2, **APU)
    assert (o.tm_trq_dNm, o.isg_trq_dNm, o.eng_trq_dNm, o.eng_spd_req_rpm, o.eng_on, o.clutch_closed) == (0,) * 6
    assert (o.work_mode, o.series_sub) == (0, 0) and o.fault_flags & Fault.SAFE_STOP


def test_braking_leaves_the_apu_charging_with_the_clutch_open():
    """R1 takes torque towards the wheels only: an APU on its own shaft keeps charging."""
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800, brk_pedal_pml=400)
    o = s.tx(tm_trq_dNm=600, **APU)
    assert o.tm_trq_dNm == 0 and (o.eng_trq_dNm, o.isg_trq_dNm) == (900, -900)


def test_braking_with_the_clutch_closed_stops_the_engine_torque():
    """R1 clutched: engine torque 0 even when the ISG would cancel it at the wheels."""
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
    s.step({"tm_spd_rpm": 1500, "eng_spd_rpm": 1500}, {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": 1500})
    s.rx(tm_spd_rpm=1500, eng_spd_rpm=1500, brk_pedal_pml=400)
    o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=1500, eng_trq_dNm=1000, isg_trq_dNm=-1000, tm_trq_dNm=-500)
    assert o.clutch_closed == 1 and o.eng_trq_dNm == 0 and o.isg_trq_dNm == -1000 and o.tm_trq_dNm == -500


def test_the_apu_isg_absorbs_what_the_engine_gives():
    """Clutch open: a generating ISG is set to absorb exactly the engine's torque; the
    engine gives no more than the ISG absorbs; a cranking ISG (motoring) is left as is."""
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800)
    o = s.tx(eng_on=1, eng_spd_req_rpm=1800, eng_trq_dNm=700, isg_trq_dNm=-1200)
    assert (o.eng_trq_dNm, o.isg_trq_dNm) == (700, -700)
    s.rx(eng_spd_rpm=1800)
    o = s.tx(eng_on=1, eng_spd_req_rpm=1800, eng_trq_dNm=1300, isg_trq_dNm=-800)
    assert (o.eng_trq_dNm, o.isg_trq_dNm) == (800, -800)
    s.rx(eng_spd_rpm=0)
    o = s.tx(eng_on=1, eng_spd_req_rpm=1000, isg_trq_dNm=400)
    assert (o.eng_trq_dNm, o.isg_trq_dNm, o.eng_on) == (0, 400, 1), "cranking"
    for isg in (0, 300):  # an ISG that absorbs nothing leaves the engine nothing to give
        s.rx(eng_spd_rpm=1800)
        o = s.tx(eng_on=1, eng_spd_req_rpm=1800, eng_trq_dNm=900, isg_trq_dNm=isg)
        assert (o.eng_trq_dNm, o.isg_trq_dNm) == (0, isg), isg


@pytest.mark.parametrize("lost", [Src.ENG, Src.ISG])
def test_engine_side_lost_means_engine_and_isg_off(lost):
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800, valid=SRC_ALL & ~lost)
    o = s.tx(tm_trq_dNm=300, **APU)
    assert (o.eng_trq_dNm, o.isg_trq_dNm, o.eng_on, o.eng_spd_req_rpm, o.clutch_closed) == (0, 0, 0, 0, 0)
    assert o.tm_trq_dNm == 300, "electric drive goes on"
    s.rx(eng_spd_rpm=1800, valid=SRC_ALL & ~lost)  # a cranking (motoring) ISG is stopped too
    o = s.tx(eng_on=1, eng_spd_req_rpm=1000, isg_trq_dNm=400)
    assert (o.isg_trq_dNm, o.eng_on) == (0, 0)


def test_engine_off_requests_no_speed():
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800)
    o = s.tx(eng_on=0, eng_spd_req_rpm=1500, eng_trq_dNm=500, isg_trq_dNm=-500)
    assert (o.eng_trq_dNm, o.eng_spd_req_rpm) == (0, 0)


def test_clutch_and_fuel_edges_are_inclusive():
    """The clutch closes at exactly eng_spd_min_rpm and holds at exactly
    clutch_hold_min_rpm; fuel flows with the ECU at exactly eng_spd_min_rpm."""
    lo, hold = CAL.eng_spd_min_rpm, CAL.clutch_hold_min_rpm
    for shaft, closes in ((lo, True), (lo - 1, False)):
        s = released_layer(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
        assert s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=shaft).clutch_closed == int(closes), shaft
    for shaft, holds in ((hold, True), (hold - 1, False)):
        s = released_layer(tm_spd_rpm=lo, eng_spd_rpm=lo)
        s.step({"tm_spd_rpm": lo, "eng_spd_rpm": lo}, {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": lo})
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
        assert s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=shaft).clutch_closed == int(holds), shaft
    for ecu, fuel in ((lo, 600), (lo - 1, 0)):
        s = released_layer(eng_spd_rpm=ecu)
        s.rx(eng_spd_rpm=ecu)
        assert s.tx(eng_on=1, eng_spd_req_rpm=1500, eng_trq_dNm=600, isg_trq_dNm=-600).eng_trq_dNm == fuel, ecu


# R8 and R2 count what reaches the wheels through a closed clutch.


def test_drive_rate_counts_engine_and_isg_through_the_clutch():
    """From 0, engine 1000 + ISG 1000 dNm clutched is 200 Nm at the wheels: R8 allows
    150 Nm, taken from the engine first."""
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
    s.step({"tm_spd_rpm": 1500, "eng_spd_rpm": 1500}, {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": 1500})
    s.rx(tm_spd_rpm=1500, eng_spd_rpm=1500)
    o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=1500, eng_trq_dNm=1000, isg_trq_dNm=1000)
    step = CAL.drive_rate_max_dNm_per_step
    assert o.eng_trq_dNm + o.isg_trq_dNm + o.tm_trq_dNm == step
    assert o.isg_trq_dNm == 1000 and o.eng_trq_dNm == step - 1000


def test_friction_counts_isg_regeneration_through_the_clutch():
    """R2: friction = pedal demand - regeneration at the wheels, the ISG's included."""
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
    s.step({"tm_spd_rpm": 1500, "eng_spd_rpm": 1500}, {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": 1500})
    s.rx(tm_spd_rpm=1500, eng_spd_rpm=1500, brk_pedal_pml=300, isg_trq_act_dNm=-1000, tm_trq_act_dNm=-3000)
    o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=1500, isg_trq_dNm=-1000, tm_trq_dNm=-3000)
    demand = 300 * CAL.brk_trq_max_Nm // 100
    assert o.brk_fric_daNm == (demand - 4000) * 533 // 10000


# R6: the reported limits, a lost limits frame meaning 0.


def test_lost_machine_limits_allow_no_torque_either_way():
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800, valid=SRC_ALL & ~Src.TM_LIM)
    assert s.tx(tm_trq_dNm=-700).tm_trq_dNm == 0, "no regeneration without TMC_Limits"
    s = released_layer(eng_spd_rpm=1800)
    s.rx(eng_spd_rpm=1800, valid=SRC_ALL & ~Src.ISG_LIM)
    o = s.tx(**APU)
    assert (o.isg_trq_dNm, o.eng_trq_dNm) == (0, 0), "no ISG torque without ISG_Limits (and the engine follows)"
    s.rx(eng_spd_rpm=0, valid=SRC_ALL & ~Src.ISG_LIM)  # nor motoring: no cranking on stale limits
    assert s.tx(eng_on=1, eng_spd_req_rpm=1000, isg_trq_dNm=400).isg_trq_dNm == 0


def test_machine_torques_are_clamped_at_exactly_the_reported_limits():
    s = released_layer(eng_spd_rpm=1800, isg_trq_gen_max_dNm=650, tm_trq_gen_max_dNm=1100)
    s.rx(eng_spd_rpm=1800, isg_trq_gen_max_dNm=650, tm_trq_gen_max_dNm=1100)
    o = s.tx(tm_trq_dNm=-1500, eng_on=1, eng_spd_req_rpm=1800, eng_trq_dNm=900, isg_trq_dNm=-900)
    assert (o.tm_trq_dNm, o.isg_trq_dNm, o.eng_trq_dNm) == (-1100, -650, 650)
    s.rx(eng_spd_rpm=1800, isg_trq_mot_max_dNm=250)
    assert s.tx(eng_on=1, eng_spd_req_rpm=1000, isg_trq_dNm=400).isg_trq_dNm == 250


def test_engine_torque_within_its_full_load_curve_at_the_speed_it_turns():
    """Clutch open: at the ECU's speed (1800 rpm -> 779.9 Nm); clutch closed: at the
    shaft's (2050 rpm: 5/6 of the way from 779.9 Nm at 1800 to 668.4 Nm at 2100), not at
    a lagging ECU value."""
    s = released_layer(eng_spd_rpm=1800, isg_trq_gen_max_dNm=9000)
    s.rx(eng_spd_rpm=1800, isg_trq_gen_max_dNm=9000)
    o = s.tx(eng_on=1, eng_spd_req_rpm=1800, eng_trq_dNm=9000, isg_trq_dNm=-9000)
    assert o.eng_trq_dNm == 7799
    shaft = 2050
    s = released_layer(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
    clutched_cmd = {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": shaft}
    for eng in (1500, 3000, 4500, 6000, 7500):  # ramp within R8
        s.step({"tm_spd_rpm": shaft, "eng_spd_rpm": shaft}, dict(clutched_cmd, eng_trq_dNm=eng))
    s.rx(tm_spd_rpm=shaft, eng_spd_rpm=1800)
    o = s.tx(**clutched_cmd, eng_trq_dNm=9000)
    assert o.clutch_closed == 1 and abs(o.eng_trq_dNm - (7799 + (6684 - 7799) * 250 / 300)) <= 1


# Each rule's hit counter counts the steps in which that rule changed a command, and
# only that rule's.

RULE_CASES = {
    "driver": ({"valid": SRC_ALL & ~Src.TM_LIM}, {"tm_trq_dNm": 500}),
    "brake_priority": ({"brk_pedal_pml": 300}, {"tm_trq_dNm": 500, "brk_fric_daNm": 2000}),
    "direction": ({"tm_spd_rpm": -200}, {"tm_trq_dNm": -500}),
    "engine_speed": ({"eng_spd_rpm": 0}, {"eng_on": 1, "eng_spd_req_rpm": 1500, "eng_trq_dNm": 500,
                                          "isg_trq_dNm": -500}),
    "limits": ({"tm_trq_mot_max_dNm": 400}, {"tm_trq_dNm": 500}),
    "rate": ({}, {"tm_trq_dNm": CAL.drive_rate_max_dNm_per_step + 1}),
    "battery": ({"p_dis_max_hW": 40, "tm_spd_rpm": 2000}, {"tm_trq_dNm": 1000}),
    "friction": ({"brk_pedal_pml": 300}, {}),
}


@pytest.mark.parametrize("rule", list(RULE_CASES))
def test_each_rule_counts_its_own_hits(rule):
    inp, prop = RULE_CASES[rule]
    s = released_layer(eng_spd_rpm=1500)
    s.rx(**dict({"eng_spd_rpm": 1500}, **inp))
    s.tx(**prop)
    hits = s.hits()
    assert hits.pop(rule) == 1, rule
    assert set(hits.values()) == {0}, hits


# Edges of R1, R2, R3 and of the release as the output hook sees it.


def test_brake_exactly_at_the_deadband_is_not_pressed():
    """R1 and R2 act on a brake above pedal_deadband_pml: at it, drive torque stays and
    the friction brake is left as proposed."""
    db = CAL.pedal_deadband_pml
    s = released_layer()
    s.rx(brk_pedal_pml=db)
    o = s.tx(tm_trq_dNm=500)
    assert o.tm_trq_dNm == 500 and o.brk_fric_daNm == 0
    s.rx(brk_pedal_pml=db + 1)
    o = s.tx(tm_trq_dNm=500)
    assert o.tm_trq_dNm == 0 and o.brk_fric_daNm == (db + 1) * CAL.brk_trq_max_Nm // 100 * 533 // 10000


def test_friction_is_the_pedal_demand_exactly_and_never_lowered():
    """R2 at full pedal: 6700 Nm at the shaft is 3571 daNm at the wheels (x 5.33); a
    strategy asking more friction keeps it; any regeneration lowers it by its share."""
    s = released_layer()
    s.rx(brk_pedal_pml=1000)
    assert s.tx().brk_fric_daNm == 67000 * 533 // 10000 == 3571
    s.rx(brk_pedal_pml=1000)
    assert s.tx(brk_fric_daNm=4000).brk_fric_daNm == 4000, "more friction than the pedal asks is kept"
    # 1 dNm of regeneration counts: pick a demand whose wheel value drops with it
    brk = next(b for b in range(6, 1000) if (b * CAL.brk_trq_max_Nm // 100 * 533) % 10000 < 533)
    demand = brk * CAL.brk_trq_max_Nm // 100
    s.rx(brk_pedal_pml=brk)
    assert s.tx().brk_fric_daNm == demand * 533 // 10000
    s.rx(brk_pedal_pml=brk, tm_trq_act_dNm=-1)
    assert s.tx(tm_trq_dNm=-1).brk_fric_daNm == (demand - 1) * 533 // 10000


def test_regeneration_at_exactly_the_minimum_speed_is_refused():
    """R3: negative motor torque only above regen_spd_min_rpm."""
    lo = CAL.regen_spd_min_rpm
    for rpm, kept in ((lo, 0), (lo + 1, -50)):
        s = released_layer(tm_spd_rpm=rpm)
        s.rx(tm_spd_rpm=rpm)
        assert s.tx(tm_trq_dNm=-50).tm_trq_dNm == kept, rpm


def test_a_strategy_safe_stop_needs_a_release_afterwards():
    """The strategy's own SAFE_STOP (e.g. no SoC yet) latches the release wait too."""
    s = released_layer()
    s.rx(acc_pedal_pml=300)
    assert s.tx(tm_trq_dNm=800, fault_flags=int(Fault.SAFE_STOP)).tm_trq_dNm == 0
    s.rx(acc_pedal_pml=300)
    o = s.tx(tm_trq_dNm=800)
    assert o.tm_trq_dNm == 0 and o.fault_flags & Fault.DRIVER_RELEASE, "pressed throughout: still waiting"
    s.rx(acc_pedal_pml=0)
    s.tx()
    s.rx(acc_pedal_pml=300)
    assert s.tx(tm_trq_dNm=800).tm_trq_dNm == 800


def test_torque_fault_clears_with_the_accelerator_exactly_at_the_deadband():
    s = released_layer()
    for _ in range(CAL.trq_mon_steps):
        s.rx(tm_trq_act_dNm=3000)
        s.tx()
    assert s.tx().fault_flags & Fault.TORQUE_MON
    s.rx(acc_pedal_pml=300)  # the driver's press after the fault
    s.tx()
    for _ in range(3 * CAL.trq_mon_steps):
        s.rx(acc_pedal_pml=CAL.pedal_deadband_pml)
        o = s.tx()
    assert o.fault_flags & Fault.TORQUE_MON == 0


def test_engine_speed_check_goes_on_after_255_steps_clutched():
    """The steps-closed count saturates: it does not wrap to 0 and pause the check."""
    shaft, d = 1500, CAL.eng_spd_plaus_rpm + 1
    s = released_layer(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
    cmd = {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": shaft}
    for _ in range(250):
        s.step({"tm_spd_rpm": shaft, "eng_spd_rpm": shaft}, cmd)
    flags = []
    for _ in range(20):
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft + d)
        flags.append(bool(s.tx(**cmd).fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE))
    assert flags.index(True) == CAL.eng_spd_plaus_steps - 1


def test_clutched_fuel_at_exactly_the_engine_minimum_speed():
    lo = CAL.eng_spd_min_rpm
    s = released_layer(tm_spd_rpm=lo, eng_spd_rpm=lo)
    s.rx(tm_spd_rpm=lo, eng_spd_rpm=lo)
    o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=lo, eng_trq_dNm=600)
    assert o.clutch_closed == 1 and o.eng_trq_dNm == 600


def test_drive_rate_from_rest_with_the_clutch_open_is_exact():
    s = released_layer()
    s.rx()
    s.tx()
    s.rx()
    assert s.tx(tm_trq_dNm=3000).tm_trq_dNm == CAL.drive_rate_max_dNm_per_step


# R7 corners: what counts, and nothing changes inside the margin.


def test_bms_limits_lost_stops_a_cranking_isg():
    """No BMS_Limits: no discharge allowance, so the ISG may not draw 5.8 kW to crank."""
    s = released_layer()
    s.rx(valid=SRC_ALL & ~Src.BMS_LIM)
    o = s.tx(eng_on=1, eng_spd_req_rpm=1000, isg_trq_dNm=500)
    assert o.isg_trq_dNm == 0


def test_a_clutched_isg_draws_at_the_shaft_speed():
    """Clutch closed: the ISG's power is taken at the shaft's speed, whatever speed
    the engine was asked for."""
    shaft = 1500
    s = released_layer(tm_spd_rpm=shaft, eng_spd_rpm=shaft, p_dis_max_hW=100)
    s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft, p_dis_max_hW=100)
    o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=0, isg_trq_dNm=1000)
    assert elec_w(1000, shaft) > 10000 - AUX_W + TOL_W + 0.03 * elec_w(1000, shaft), "the case is over the limit"
    assert o.isg_trq_dNm == 0


def test_inside_the_charge_margin_nothing_is_trimmed():
    """Both machines generating, the total between the charge allowance and the
    allowance plus the margin: no torque changes."""
    tm_rpm, isg_rpm = 2000, 2000
    p_tm, p_isg = elec_w(-1000, tm_rpm), elec_w(-500, isg_rpm)  # about -18.8 and -9.4 kW
    total = -(p_tm + p_isg)
    chg_hW = math.ceil((total - 0.5 * (TOL_W + 0.03 * total) - AUX_W) / 100)  # halfway into the margin
    assert chg_hW * 100 + AUX_W < total < chg_hW * 100 + AUX_W + TOL_W + 0.03 * total
    s = released_layer(tm_spd_rpm=tm_rpm, eng_spd_rpm=isg_rpm, p_chg_max_hW=chg_hW)
    s.rx(tm_spd_rpm=tm_rpm, eng_spd_rpm=isg_rpm, p_chg_max_hW=chg_hW)
    o = s.tx(tm_trq_dNm=-1000, eng_on=1, eng_spd_req_rpm=isg_rpm, eng_trq_dNm=500, isg_trq_dNm=-500)
    assert (o.tm_trq_dNm, o.isg_trq_dNm, o.eng_trq_dNm) == (-1000, -500, 500)


def test_a_motoring_drive_motor_is_not_trimmed_for_an_overcharging_apu():
    """APU charging past the limit while the motor drives: the drive motor's draw only
    helps; the ISG (and the engine with it) is cut to what the battery and the motor take."""
    s = released_layer(tm_spd_rpm=1000, eng_spd_rpm=2000, p_chg_max_hW=50)
    for tm in (1000, 2000):  # ramp the drive within R8
        s.step({"tm_spd_rpm": 1000, "eng_spd_rpm": 2000, "p_chg_max_hW": 50}, {"tm_trq_dNm": tm})
    s.rx(tm_spd_rpm=1000, eng_spd_rpm=2000, p_chg_max_hW=50)
    o = s.tx(tm_trq_dNm=2000, eng_on=1, eng_spd_req_rpm=2000, eng_trq_dNm=2000, isg_trq_dNm=-2000)
    assert o.tm_trq_dNm == 2000
    room = 5000 + AUX_W + elec_w(2000, 1000)  # W the battery and the motor can take
    assert -o.isg_trq_dNm == pytest.approx(trq_for_w(room / ETA, 2000), abs=2)
    assert o.eng_trq_dNm == -o.isg_trq_dNm


def test_friction_credits_only_the_regeneration_delivered():
    """R2 with the clutch closed: the regeneration at the wheels is the drive motor's,
    the ISG's and the engine's delivered torque together (their status frames), never
    more than commanded; with the ISG or the engine lost the clutch opens and only the
    drive motor's counts."""
    inp = {"tm_spd_rpm": 1500, "eng_spd_rpm": 1500, "brk_pedal_pml": 300}
    demand = 300 * CAL.brk_trq_max_Nm // 100
    cmd = {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": 1500, "tm_trq_dNm": -3000, "isg_trq_dNm": -1000}
    cases = [  # (actual torques, lost sources, regeneration credited at the shaft)
        ({"tm_trq_act_dNm": -3000, "isg_trq_act_dNm": -1000, "eng_trq_act_dNm": 0}, 0, 4000),
        ({"tm_trq_act_dNm": -3000, "isg_trq_act_dNm": -1000, "eng_trq_act_dNm": 300}, 0, 3700),
        ({"tm_trq_act_dNm": -2000, "isg_trq_act_dNm": -500, "eng_trq_act_dNm": 0}, 0, 2500),
        ({"tm_trq_act_dNm": -9000, "isg_trq_act_dNm": -1000, "eng_trq_act_dNm": 0}, 0, 4000),
        ({"tm_trq_act_dNm": -3000, "isg_trq_act_dNm": -1000, "eng_trq_act_dNm": 0}, Src.ISG, 3000),
        ({"tm_trq_act_dNm": -3000, "isg_trq_act_dNm": -1000, "eng_trq_act_dNm": 300}, Src.ENG, 3000),
    ]
    for act, lost, credited in cases:
        s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
        s.step({"tm_spd_rpm": 1500, "eng_spd_rpm": 1500}, {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": 1500})
        s.rx(**inp, **act)
        s.inp.valid = SRC_ALL & ~lost  # lost after the input hook: the output hook sees it
        o = s.tx(**cmd)
        # the engine side lost opens the clutch (R4): only the drive motor's regeneration counts
        assert bool(o.clutch_closed) == (not lost)
        assert o.brk_fric_daNm == (demand - credited) * 533 // 10000, (act, lost)


def test_a_second_torque_fault_needs_its_own_press_and_release():
    """The press that clears a latched fault must come after that fault: one seen in an
    earlier episode does not count (mutant: the pressed mark not reset once the fault
    has cleared)."""
    n = CAL.trq_mon_steps
    s = released_layer()

    def episode() -> None:
        for _ in range(n):  # the drive motor reports torque it was never asked for
            s.rx(tm_trq_act_dNm=3000)
            s.tx()
        assert s.tx().fault_flags & Fault.TORQUE_MON

    episode()
    s.rx(acc_pedal_pml=300)  # the driver's press, then the release: cleared
    s.tx()
    for _ in range(3 * n):
        s.rx(acc_pedal_pml=0)
        o = s.tx()
    assert o.fault_flags & Fault.TORQUE_MON == 0
    episode()  # again, with the accelerator released all along
    for _ in range(3 * n):
        s.rx(acc_pedal_pml=0)
        o = s.tx()
    assert o.fault_flags & Fault.TORQUE_MON, "no press since this fault: still latched"
    s.rx(acc_pedal_pml=300)
    s.tx()
    s.rx(acc_pedal_pml=0)
    assert s.tx().fault_flags & Fault.TORQUE_MON == 0


def test_closing_the_clutch_needs_the_engine_minimum_not_the_hold_speed():
    """Closing needs eng_spd_min_rpm; only a clutch already closed may stay down to
    clutch_hold_min_rpm (mutant: the hold speed used for closing too)."""
    assert CAL.clutch_hold_min_rpm < CAL.eng_spd_min_rpm
    n = CAL.eng_spd_min_rpm - 1
    s = released_layer(tm_spd_rpm=n, eng_spd_rpm=n)
    s.rx(tm_spd_rpm=n, eng_spd_rpm=n)
    assert s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=n).clutch_closed == 0
    m = CAL.eng_spd_min_rpm
    s.rx(tm_spd_rpm=m, eng_spd_rpm=m)
    assert s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=m).clutch_closed == 1
    s.rx(tm_spd_rpm=n, eng_spd_rpm=n)  # closed: held down to the hold speed
    assert s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=n).clutch_closed == 1


def test_braking_with_the_clutch_closed_takes_a_motoring_isg_off():
    """R1 clutched: a motoring ISG drives the wheels through the clutch, so it goes to 0
    (mutant: only the drive motor and the engine limited)."""
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
    s.step({"tm_spd_rpm": 1500, "eng_spd_rpm": 1500}, {"clutch_closed": 1, "eng_on": 1, "eng_spd_req_rpm": 1500})
    s.rx(tm_spd_rpm=1500, eng_spd_rpm=1500, brk_pedal_pml=400)
    o = s.tx(clutch_closed=1, eng_on=1, eng_spd_req_rpm=1500, isg_trq_dNm=500)
    assert o.clutch_closed == 1 and o.isg_trq_dNm == 0 and o.eng_trq_dNm == 0


# R7 at its exact edges. The layer works in whole watts (docs/safety.md, R7): the power
# of a torque is trunc(dNm x rpm x 10472 / 10^6) W, the electric power that divided by
# eta (motoring) or multiplied by it (generating) with truncation, the margin 500 W plus
# trunc(3 % of the power moved). Written again here from that statement, so the tests
# can put a command on the limit to the watt: at the limit it passes, one watt over it
# is trimmed (mutants: > for >=, the margin's 100 changed, a 0 W limit made 1 W).


def _tdiv(a: int, b: int) -> int:
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def fw_elec_w(trq_dNm: int, rpm: int) -> int:
    m = _tdiv(trq_dNm * rpm * 10472, 1_000_000)
    return _tdiv(m * 100, CAL.eta_elec_pct) if m > 0 else _tdiv(m * CAL.eta_elec_pct, 100)


def fw_tol_w(p_tm_w: int, p_isg_w: int = 0) -> int:
    return TOL_W + _tdiv((abs(p_tm_w) + abs(p_isg_w)) * CAL.bms_pwr_tol_pct, 100)


def first_torque(pred, rpm: int, torques) -> int:
    """The first torque of `torques` whose electric power at `rpm` meets `pred(p)`."""
    return next(t for t in torques if pred(fw_elec_w(t, rpm)))


RPM = 90  # about 1 W per dNm: the powers step finely


def test_discharge_exactly_at_the_limit_passes_one_watt_over_is_trimmed():
    dis = 4000 - AUX_W
    at = first_torque(lambda p: p == dis + fw_tol_w(p), RPM, range(100, 1500))
    over = first_torque(lambda p: p > dis + fw_tol_w(p), RPM, range(at + 1, 1500))
    assert fw_elec_w(over, RPM) - dis - fw_tol_w(fw_elec_w(over, RPM)) == 1, "one watt over"
    for want, kept in ((at, True), (over, False)):
        s = released_layer(tm_spd_rpm=RPM, p_dis_max_hW=40)
        s.rx(tm_spd_rpm=RPM, p_dis_max_hW=40)
        got = s.tx(tm_trq_dNm=want).tm_trq_dNm
        assert (got == want) == kept, (want, got)


def test_charge_exactly_at_the_limit_passes_one_watt_over_is_trimmed():
    chg = 4000 + AUX_W
    at = first_torque(lambda p: p == -(chg + fw_tol_w(p)), RPM, range(-100, -30000, -1))
    over = first_torque(lambda p: p < -(chg + fw_tol_w(p)), RPM, range(at - 1, -30000, -1))
    for want, kept in ((at, True), (over, False)):
        s = released_layer(tm_spd_rpm=RPM, p_chg_max_hW=40)
        s.rx(tm_spd_rpm=RPM, p_chg_max_hW=40)
        got = s.tx(tm_trq_dNm=want).tm_trq_dNm
        assert (got == want) == kept, (want, got)


def test_a_discharge_limit_below_the_auxiliary_load_leaves_nothing_for_the_machines():
    """p_dis 2 kW < the 3 kW auxiliary load: the machines get 0 W, not 1 W: the margin
    alone passes, one watt more is trimmed (mutant: the floor at 0 made 1)."""
    at = first_torque(lambda p: p == fw_tol_w(p), RPM, range(10, 3000))
    over = first_torque(lambda p: p == fw_tol_w(p) + 1, RPM, range(at, 3000))
    for want, kept in ((at, True), (over, False)):
        s = released_layer(tm_spd_rpm=RPM, p_dis_max_hW=20)
        s.rx(tm_spd_rpm=RPM, p_dis_max_hW=20)
        assert (s.tx(tm_trq_dNm=want).tm_trq_dNm == want) == kept, want


LOST_BMS_LIM = SRC_ALL & ~Src.BMS_LIM


def test_lost_battery_limits_ignore_the_stale_values_a_port_passes():
    """A port may keep the last received limits in its inputs and only clear the valid
    bit: R7 then allows 0 W both ways, whatever the values say (mutants: the valid check
    forced true). The inputs say 300 kW."""
    s = released_layer(eng_spd_rpm=1500)
    s.rx(eng_spd_rpm=1500, valid=LOST_BMS_LIM)
    assert s.tx(isg_trq_dNm=600, eng_spd_req_rpm=1500, eng_on=1).isg_trq_dNm == 0, "no cranking draw"
    s = released_layer()
    s.rx(valid=LOST_BMS_LIM)
    assert s.tx(tm_trq_dNm=-2000).tm_trq_dNm == 0, "no regeneration"


def test_lost_battery_limits_allow_the_margin_and_not_one_watt_more():
    """With the limits lost the allowance is 0 W plus the margin, both ways (mutants:
    the lost limits made 1 W)."""
    at = first_torque(lambda p: p == -fw_tol_w(p), RPM, range(-10, -3000, -1))
    over = first_torque(lambda p: p == -fw_tol_w(p) - 1, RPM, range(at, -3000, -1))
    for want, kept in ((at, True), (over, False)):
        s = released_layer(tm_spd_rpm=RPM)
        s.rx(tm_spd_rpm=RPM, valid=LOST_BMS_LIM)
        assert (s.tx(tm_trq_dNm=want).tm_trq_dNm == want) == kept, want
    n_eng = 1010  # the ISG cranking the APU: drive torque is cut anyway (R5)
    over = first_torque(lambda p: p == fw_tol_w(p) + 1, n_eng, range(1, 3000))
    at = over - 1  # ~12 W per dNm here: the torque below is the last inside
    assert fw_elec_w(at, n_eng) <= fw_tol_w(fw_elec_w(at, n_eng))
    for want, kept in ((at, True), (over, False)):
        s = released_layer(eng_spd_rpm=n_eng)
        s.rx(eng_spd_rpm=n_eng, valid=LOST_BMS_LIM)
        got = s.tx(isg_trq_dNm=want, eng_spd_req_rpm=n_eng, eng_on=1).isg_trq_dNm
        assert (got == want) == kept, (want, got)


def test_a_clutched_isg_is_judged_at_the_shaft_speed():
    """Clutch closed, the ISG turns with the shaft (1250 rpm): its draw is judged there,
    not at the ECU's 1340 rpm, which is within the cross-check's band (mutant: the
    clutch ignored, the higher of the ECU's speed and the set-point taken)."""
    dis = 4000 - AUX_W
    assert fw_elec_w(100, 1250) <= dis + fw_tol_w(0, fw_elec_w(100, 1250))
    assert fw_elec_w(100, 1340) > dis + fw_tol_w(0, fw_elec_w(100, 1340))
    s = released_layer(tm_spd_rpm=1250, eng_spd_rpm=1340)
    s.rx(tm_spd_rpm=1250, eng_spd_rpm=1340, p_dis_max_hW=40)
    o = s.tx(isg_trq_dNm=100, eng_on=1, clutch_closed=1, eng_spd_req_rpm=1250)
    assert (o.isg_trq_dNm, o.clutch_closed) == (100, 1)


def test_an_isg_at_one_dnm_motoring_is_judged_at_its_higher_speed():
    """The smallest motoring torque is motoring: with the clutch open it is judged at the
    higher of the ECU's speed (1000 rpm) and the set-point (2000 rpm), 22 W, not 11 W;
    the drive motor on the limit then gives way (mutant: motoring from 2 dNm on)."""
    dis, hi, lo = 4000 - AUX_W, fw_elec_w(1, 2000), fw_elec_w(1, 1000)
    tm = first_torque(lambda p: p + hi > dis + fw_tol_w(p, hi) and p + lo <= dis + fw_tol_w(p, lo),
                      RPM, range(100, 1500))
    s = released_layer(tm_spd_rpm=RPM, eng_spd_rpm=1000)
    s.rx(tm_spd_rpm=RPM, eng_spd_rpm=1000, p_dis_max_hW=40)
    o = s.tx(tm_trq_dNm=tm, isg_trq_dNm=1, eng_on=1, eng_spd_req_rpm=2000)
    assert o.isg_trq_dNm == 1 and o.tm_trq_dNm < tm


def test_a_drive_motor_at_standstill_draws_nothing_and_keeps_its_launch_torque():
    """At 0 rpm the drive motor moves no power, so R7 does not take its torque when the
    ISG is what passes a limit: the ISG gives way (mutants: the motor's trim entered at
    0 W, on both sides). At 1 W the motor is trimmed first."""
    s = released_layer(tm_spd_rpm=0, eng_spd_rpm=1500)
    s.rx(tm_spd_rpm=0, eng_spd_rpm=1500, p_dis_max_hW=40)
    o = s.tx(tm_trq_dNm=1000, isg_trq_dNm=600, eng_spd_req_rpm=1500, eng_on=1)
    assert (o.tm_trq_dNm, o.isg_trq_dNm) == (1000, 0), "discharge: the cranking ISG is cut"
    s = released_layer(tm_spd_rpm=0, eng_spd_rpm=1500)
    s.rx(tm_spd_rpm=0, eng_spd_rpm=1500, p_chg_max_hW=40)
    o = s.tx(tm_trq_dNm=1000, isg_trq_dNm=-3000, eng_trq_dNm=3000, eng_spd_req_rpm=1500, eng_on=1)
    assert o.tm_trq_dNm == 1000 and o.isg_trq_dNm > -3000, "charge: the APU gives way"
    assert fw_elec_w(1, 100) == 1
    s = released_layer(tm_spd_rpm=100, eng_spd_rpm=1500)
    s.rx(tm_spd_rpm=100, eng_spd_rpm=1500, p_dis_max_hW=40)
    o = s.tx(tm_trq_dNm=1, isg_trq_dNm=600, eng_spd_req_rpm=1500, eng_on=1)
    assert (o.tm_trq_dNm, o.isg_trq_dNm) == (0, 0), "1 W: the motor first, then the ISG"


def test_the_apu_over_the_charge_limit_keeps_exactly_the_generation_allowed():
    """The ISG's generating torque after the cut is the one whose electric power (mech x
    eta) fills the charge limit: torque = (P / eta) / w, truncated; the engine gives way
    by the same amount, down to exactly 0 (mutants: the ISG's torque computed as if
    motoring; the engine's floor made 1 dNm)."""
    chg, n = 4000 + AUX_W, 1500
    allowed = _tdiv(_tdiv(chg * 100, CAL.eta_elec_pct) * 95493, n * 1000)
    assert fw_elec_w(-allowed, n) >= -chg > fw_elec_w(-allowed - 2, n)
    s = released_layer(tm_spd_rpm=0, eng_spd_rpm=n)  # the APU on its own
    s.rx(tm_spd_rpm=0, eng_spd_rpm=n, p_chg_max_hW=40)
    o = s.tx(isg_trq_dNm=-3000, eng_trq_dNm=3000, eng_spd_req_rpm=n, eng_on=1)
    assert (o.isg_trq_dNm, o.eng_trq_dNm) == (-allowed, allowed)
    # Spinning up (ECU 1500 rpm, set-point 1600 rpm): judged at the higher speed, where
    # the same torque charges more (mutant: the lower speed taken).
    s = released_layer(tm_spd_rpm=0, eng_spd_rpm=n)
    s.rx(tm_spd_rpm=0, eng_spd_rpm=n, p_chg_max_hW=40)
    o = s.tx(isg_trq_dNm=-3000, eng_trq_dNm=3000, eng_spd_req_rpm=1600, eng_on=1)
    assert o.isg_trq_dNm == -_tdiv(_tdiv(chg * 100, CAL.eta_elec_pct) * 95493, 1600 * 1000)
    s = released_layer(tm_spd_rpm=n, eng_spd_rpm=n)  # clutched: the engine gives 30 Nm only
    s.rx(tm_spd_rpm=n, eng_spd_rpm=n, p_chg_max_hW=40)
    o = s.tx(isg_trq_dNm=-3000, eng_trq_dNm=300, eng_on=1, clutch_closed=1)
    assert (o.isg_trq_dNm, o.eng_trq_dNm, o.clutch_closed) == (-allowed, 0, 1)


def test_the_apu_within_the_charge_margin_is_left_alone():
    """Charging 200 W over the limit is inside the margin (500 W + 3 %): nothing is cut
    (mutants: the ISG's cut entered without the over-charge test)."""
    chg, n = 4000 + AUX_W, 1500
    isg = first_torque(lambda p: p <= -(chg + 200), n, range(-1, -8000, -1))
    assert fw_elec_w(isg, n) >= -(chg + fw_tol_w(fw_elec_w(isg, n)))
    s = released_layer(tm_spd_rpm=0, eng_spd_rpm=n)
    s.rx(tm_spd_rpm=0, eng_spd_rpm=n, p_chg_max_hW=40)
    o = s.tx(isg_trq_dNm=isg, eng_trq_dNm=-isg, eng_spd_req_rpm=n, eng_on=1)
    assert (o.isg_trq_dNm, o.eng_trq_dNm) == (isg, -isg)
