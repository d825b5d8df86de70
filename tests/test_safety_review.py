"""The outside review of the safety layer (issue 8; its report's finding numbers in
each docstring): proposals the current strategy does not make, but a wrong one could,
each let through by the layer before its fix. Each test failed before the fix."""

from __future__ import annotations

import math

from test_safety_kills import AUX_W, CAL, TOL_W, Layer, elec_w, released_layer

from pyhil.controller import Fault, RawOutputs


def battery_w(o: RawOutputs, shaft_rpm: int, apu_rpm: int) -> float:
    """Electric power of both machines, the ISG at the speed it really turns."""
    n_isg = shaft_rpm if o.clutch_closed else apu_rpm
    return elec_w(o.tm_trq_dNm, shaft_rpm) + elec_w(o.isg_trq_dNm, n_isg)


def margin_w(p_w: float) -> float:
    return TOL_W + CAL.bms_pwr_tol_pct / 100 * p_w + 25.0


def test_f1_the_charge_check_judges_what_the_discharge_cut_left():
    """F1: a motoring ISG cut to 0 by the discharge check no longer offsets the drive
    motor's regeneration on the charge side (was: 28 kW into a battery taking 3 kW)."""
    inp = dict(tm_spd_rpm=1500, eng_spd_rpm=3000, p_dis_max_hW=0, p_chg_max_hW=0)
    s = released_layer(**inp)
    s.rx(**inp)
    o = s.tx(tm_trq_dNm=-2000, isg_trq_dNm=3000, eng_spd_req_rpm=3000, eng_on=1)
    p = battery_w(o, 1500, 3000)
    assert o.isg_trq_dNm == 0
    assert p >= -(AUX_W + margin_w(abs(p))), f"{p:.0f} W charged, {AUX_W} W allowed"


def test_f2_the_isg_is_judged_at_the_speed_the_apu_turns():
    """F2: an ISG motoring the APU at 2000 rpm draws power even if the strategy's
    set-point says 0 rpm (was: 140 kW drawn with no discharge allowance)."""
    inp = dict(tm_spd_rpm=1000, eng_spd_rpm=2000, p_dis_max_hW=0, p_chg_max_hW=0)
    s = released_layer(**inp)
    s.rx(**inp)
    o = s.tx(isg_trq_dNm=6000, eng_on=0, eng_spd_req_rpm=0)
    assert battery_w(o, 1000, 2000) <= margin_w(0.0) and o.isg_trq_dNm == 0


def test_f2_a_set_point_above_the_real_speed_does_not_hide_regeneration():
    """F2, the other side: a motoring ISG counted at a set-point faster than the APU
    turns offsets regeneration it does not offset."""
    inp = dict(tm_spd_rpm=1500, eng_spd_rpm=800, p_chg_max_hW=0)
    s = released_layer(**inp)
    s.rx(**inp)
    o = s.tx(tm_trq_dNm=-3000, isg_trq_dNm=1500, eng_on=1, eng_spd_req_rpm=3000)
    p = battery_w(o, 1500, 800)
    assert p >= -(AUX_W + margin_w(abs(p))), f"{p:.0f} W charged at the real APU speed"


def test_f3_less_regeneration_does_not_undo_the_rate_limit():
    """F3: R7 trims a regenerating drive motor towards 0 after R8; with the clutch
    closed and the engine pushing, the wheels' torque rose by 429 Nm in one step."""
    inp = dict(tm_spd_rpm=1500, eng_spd_rpm=1500, p_chg_max_hW=0)
    s = released_layer(**inp)
    s.rx(**inp)
    o = s.tx(tm_trq_dNm=-3000, eng_trq_dNm=4500, eng_on=1, eng_spd_req_rpm=1500, clutch_closed=1)
    wheel = o.tm_trq_dNm + (o.eng_trq_dNm + o.isg_trq_dNm if o.clutch_closed else 0)
    assert wheel <= CAL.drive_rate_max_dNm_per_step
    p = battery_w(o, 1500, 1500)
    assert p >= -(AUX_W + margin_w(abs(p)))


def test_f9_a_negative_engine_proposal_never_makes_the_isg_motor():
    """F9: the APU balance kept a negative engine torque and turned a generating ISG
    into a motoring one (-10 Nm proposed, +500 Nm out)."""
    inp = dict(tm_spd_rpm=1000, eng_spd_rpm=1500)
    s = released_layer(**inp)
    for eng in (-5000, -32768):
        s.rx(**inp)
        o = s.tx(isg_trq_dNm=-100, eng_trq_dNm=eng, eng_on=1, eng_spd_req_rpm=1500)
        assert o.eng_trq_dNm == 0 and -100 <= o.isg_trq_dNm <= 0, eng


def test_f7_engine_speed_fault_does_not_rearm_on_a_pedal_that_is_simply_up():
    """F7: braking with the clutch held closed and a wrong ECU speed, the fault cleared
    the step after it opened the clutch, and the clutch re-closed every 130 ms."""
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
    last = RawOutputs()
    clutch = []
    for _ in range(60):
        s.rx(tm_spd_rpm=1500, eng_spd_rpm=700, brk_pedal_pml=200, tm_trq_act_dNm=last.tm_trq_dNm)
        last = s.tx(clutch_closed=1, tm_trq_dNm=-2000, eng_on=0)
        clutch.append(last.clutch_closed)
    first_open = clutch.index(0)
    assert not any(clutch[first_open:]), "the clutch stays open until a driver action"
    assert last.fault_flags & Fault.ENG_SPEED_IMPLAUSIBLE


def test_f8_torque_fault_does_not_rearm_while_braking_and_friction_covers_the_motor():
    """F8: a drive motor that gives no regeneration while the driver brakes: the fault
    cleared on the released accelerator and re-tripped every 200 ms, and R2 credited
    the regeneration commanded but not delivered (friction 10 % short in 60 % of steps)."""
    s = released_layer()
    demand = 300 * CAL.brk_trq_max_Nm // 100 * 533 // 10000
    flags, short = [], 0
    for _ in range(100):
        s.rx(brk_pedal_pml=300, tm_trq_act_dNm=0)
        o = s.tx(tm_trq_dNm=-2000, brk_fric_daNm=0)
        flags.append(bool(o.fault_flags & Fault.TORQUE_MON))
        short += o.brk_fric_daNm < demand
    assert short == 0, f"{short} steps with friction short of the pedal"
    detected = flags.index(True)
    assert all(flags[detected:]), "latched until the driver presses and releases"


def test_t3_the_drive_motor_stays_under_its_torque_curve():
    """T3: R6 holds the drive motor to its torque curve when TMC_Limits reports more
    (2400 rpm -> 514.9 Nm on the curve)."""
    s = released_layer(tm_spd_rpm=2400, tm_trq_mot_max_dNm=30000)
    for tm in (1500, 3000, 4500, 6000):  # ramp within R8
        s.rx(tm_spd_rpm=2400)
        o = s.tx(tm_trq_dNm=tm)
    assert o.tm_trq_dNm == 5149
    s = released_layer(tm_spd_rpm=2400, tm_trq_gen_max_dNm=30000)
    s.rx(tm_spd_rpm=2400)
    assert s.tx(tm_trq_dNm=-9000).tm_trq_dNm == -5149


def test_the_layer_only_takes_torque_away():
    """Whatever the proposal, each machine's torque keeps its sign and does not grow."""
    s = released_layer(eng_spd_rpm=1500)
    for prop in (dict(isg_trq_dNm=-100, eng_trq_dNm=-5000, eng_on=1, eng_spd_req_rpm=1500),
                 dict(tm_trq_dNm=-3000, isg_trq_dNm=1500, eng_on=1, eng_spd_req_rpm=3000),
                 dict(tm_trq_dNm=1000, isg_trq_dNm=-800, eng_trq_dNm=300, eng_on=1, eng_spd_req_rpm=1500)):
        s.rx(eng_spd_rpm=1500, p_chg_max_hW=0)
        o = s.tx(**prop)
        for k in ("tm_trq_dNm", "isg_trq_dNm", "eng_trq_dNm"):
            p, q = prop.get(k, 0), getattr(o, k)
            assert abs(q) <= abs(p) and (q == 0 or math.copysign(1, q) == math.copysign(1, p)), (prop, k, q)


def test_the_final_check_is_quiet_when_the_repairs_hold():
    """The fallback (the final check failing) never fires on these proposals: the
    repairs leave a command within every rule."""
    s = Layer()
    s.step({}, {})
    for tm in (-3000, 1500, 3000):
        s.rx(tm_spd_rpm=1500, eng_spd_rpm=1500, p_chg_max_hW=0, brk_pedal_pml=0)
        s.tx(tm_trq_dNm=tm, eng_trq_dNm=4500, eng_on=1, eng_spd_req_rpm=1500, clutch_closed=1)
    assert s.hits()["fallback"] == 0


def test_f6_no_clutch_and_no_fuel_at_engine_overspeed():
    """F6: the clutch stayed closed with 668 Nm of engine torque at 3200 rpm (the
    engine's maximum is eng_spd_max_rpm, 2100). The clutch opens above the maximum; the
    engine gets no fuel above the maximum plus the cross-check's band."""
    hi = CAL.eng_spd_max_rpm
    s = released_layer(tm_spd_rpm=1500, eng_spd_rpm=1500)
    cmd = dict(clutch_closed=1, eng_on=1, eng_spd_req_rpm=1500, eng_trq_dNm=1000)
    for shaft in (1500, 1800, hi):
        s.rx(tm_spd_rpm=shaft, eng_spd_rpm=shaft)
        assert s.tx(**cmd).clutch_closed == 1, shaft
    s.rx(tm_spd_rpm=hi + 1, eng_spd_rpm=hi + 1)
    o = s.tx(**cmd)
    assert o.clutch_closed == 0 and o.eng_trq_dNm == 0, "open: the engine has nothing to push"
    over = hi + CAL.eng_spd_plaus_rpm
    for ecu, fuel in ((over, 600), (over + 1, 0)):  # APU on its own shaft
        t = released_layer(eng_spd_rpm=ecu)
        t.rx(eng_spd_rpm=ecu)
        assert t.tx(eng_on=1, eng_spd_req_rpm=hi, eng_trq_dNm=600, isg_trq_dNm=-600).eng_trq_dNm == fuel, ecu


# The final check as a predicate (vcu_safety_rules_hold): it must refuse a command that
# breaks any one rule, so that the fallback would catch a repair that undid another.

import ctypes as C  # noqa: E402

from test_safety_kills import LIB  # noqa: E402

from pyhil.controller import SRC_ALL, Src  # noqa: E402

BREAKS = {  # (inputs, command) breaking one rule, after a released, healthy step
    "R1 brake": ({"brk_pedal_pml": 300}, {"tm_trq_dNm": 100}),
    "R1 clutched engine": ({"brk_pedal_pml": 300, "tm_spd_rpm": 1500, "eng_spd_rpm": 1500},
                           {"clutch_closed": 1, "eng_on": 1, "eng_trq_dNm": 100}),
    "R3 direction": ({"tm_spd_rpm": -100}, {"tm_trq_dNm": -100}),
    "R4 side lost": ({"valid": SRC_ALL & ~Src.ENG}, {"isg_trq_dNm": -100}),
    "R4 clutch low": ({"tm_spd_rpm": 1000, "eng_spd_rpm": 1000}, {"clutch_closed": 1, "eng_on": 1}),
    "R4 clutch overspeed": ({"tm_spd_rpm": 2200, "eng_spd_rpm": 2200}, {"clutch_closed": 1, "eng_on": 1}),
    "R4 APU balance": ({"eng_spd_rpm": 1500}, {"eng_on": 1, "eng_trq_dNm": 500, "isg_trq_dNm": -100}),
    "R4 fuel cold": ({"eng_spd_rpm": 800}, {"eng_on": 1, "eng_trq_dNm": 100, "isg_trq_dNm": -100}),
    "R4 fuel off": ({"eng_spd_rpm": 1500}, {"eng_on": 0, "eng_trq_dNm": 100, "isg_trq_dNm": -100}),
    "R6 motor": ({"tm_trq_mot_max_dNm": 100}, {"tm_trq_dNm": 101}),
    "R6 motor curve": ({"tm_spd_rpm": 2400}, {"tm_trq_dNm": -5150}),
    "R6 ISG": ({"isg_trq_gen_max_dNm": 100, "eng_spd_rpm": 1500}, {"eng_on": 1, "isg_trq_dNm": -101}),
    "R6 engine": ({"eng_spd_rpm": 1500}, {"eng_on": 1, "eng_trq_dNm": 8300, "isg_trq_dNm": -9000}),
    "R7 discharge": ({"p_dis_max_hW": 40, "tm_spd_rpm": 2000}, {"tm_trq_dNm": 1000}),
    "R7 charge": ({"p_chg_max_hW": 0, "tm_spd_rpm": 2000}, {"tm_trq_dNm": -1000}),
    "R8 rate": ({}, {"tm_trq_dNm": CAL.drive_rate_max_dNm_per_step + 1}),
    "R5 waiting": ({"valid": SRC_ALL & ~Src.PEDAL}, {"tm_trq_dNm": 100}),
}


def holds(s: Layer, inp: dict, cmd: dict) -> bool:
    """The predicate after the input hook has seen `inp` (as vcu_safety_tx calls it)."""
    s.rx(**inp)
    o = RawOutputs(**cmd)
    return bool(LIB.vcu_safety_rules_hold(s.state, C.byref(CAL), C.byref(s.inp), C.byref(o)))


def test_the_final_check_refuses_a_command_that_breaks_any_rule():
    for name, (inp, cmd) in BREAKS.items():
        s = released_layer()
        assert not holds(s, inp, cmd), name
        assert holds(s, inp, {}), f"{name}: the safe command always holds"


# The final check at the exact edges (the survivors of mutation sweep 5 in the predicates):
# one dNm beyond a rule must be refused, the command on the edge accepted.

LOST = {name: SRC_ALL & ~src for name, src in (("tm_lim", Src.TM_LIM), ("isg_lim", Src.ISG_LIM),
                                               ("bms_lim", Src.BMS_LIM))}
EDGE_BREAKS = {
    "R5 waiting, 1 dNm": ({"valid": SRC_ALL & ~Src.PEDAL}, {"tm_trq_dNm": 1}),
    "R5 waiting, clutched ISG 1 dNm": ({"valid": SRC_ALL & ~Src.PEDAL, "tm_spd_rpm": 1500, "eng_spd_rpm": 1500},
                                       {"clutch_closed": 1, "eng_on": 1, "isg_trq_dNm": 1}),
    "R3 at the regen threshold": ({"tm_spd_rpm": CAL.regen_spd_min_rpm}, {"tm_trq_dNm": -100}),
    "R4 APU 1 dNm unabsorbed": ({"eng_spd_rpm": 1500}, {"eng_on": 1, "eng_trq_dNm": 1}),
    "R4 fuel off, 1 dNm": ({"eng_spd_rpm": 1500}, {"eng_on": 0, "eng_trq_dNm": 1, "isg_trq_dNm": -1}),
    # A port may keep the last limits in its inputs and clear only the valid bit: 0 then.
    "R6 motor limits lost, +1": ({"valid": LOST["tm_lim"]}, {"tm_trq_dNm": 1}),
    "R6 motor limits lost, -1": ({"valid": LOST["tm_lim"]}, {"tm_trq_dNm": -1}),
    "R6 ISG limits lost, +1": ({"valid": LOST["isg_lim"], "eng_spd_rpm": 1500}, {"eng_on": 1, "isg_trq_dNm": 1}),
    "R6 ISG limits lost, -1": ({"valid": LOST["isg_lim"], "eng_spd_rpm": 1500},
                               {"eng_on": 1, "eng_trq_dNm": 1, "isg_trq_dNm": -1}),
    "R7 limits lost, discharge": ({"valid": LOST["bms_lim"], "eng_spd_rpm": 1500}, {"eng_on": 1, "isg_trq_dNm": 600}),
    "R7 limits lost, charge": ({"valid": LOST["bms_lim"]}, {"tm_trq_dNm": -2000}),
}


def test_the_final_check_refuses_one_dnm_beyond_a_rule():
    for name, (inp, cmd) in EDGE_BREAKS.items():
        s = released_layer()
        assert not holds(s, inp, cmd), name
        assert holds(s, inp, {}), f"{name}: the safe command always holds"


def test_the_final_check_judges_a_clutched_engine_at_the_shaft_speed():
    """Clutch closed: the engine's full load is read at the shaft's speed, whatever the
    ECU reports (within the cross-check's band): the largest torque accepted at 1300 rpm
    with the ECU agreeing is the largest accepted with the ECU at 1420 rpm (mutants: the
    ECU's speed taken, or the clutch ignored)."""
    def largest(shaft: int, ecu: int) -> int:
        """The largest engine torque accepted; the drive motor takes it back (R8) and the
        battery limits are wide, so full load is what binds."""
        inp = {"tm_spd_rpm": shaft, "eng_spd_rpm": ecu, "p_dis_max_hW": 60000, "p_chg_max_hW": 60000}
        lo, hi = 0, 20000
        while lo < hi:  # the predicate is monotonic in the engine torque
            mid = (lo + hi + 1) // 2
            ok = holds(released_layer(), inp, {"clutch_closed": 1, "eng_on": 1, "eng_trq_dNm": mid,
                                               "tm_trq_dNm": 100 - mid})
            lo, hi = (mid, hi) if ok else (lo, mid - 1)
        return lo

    at_shaft = largest(1300, 1300)
    assert 0 < at_shaft < 20000
    assert largest(1300, 1420) == at_shaft and largest(1300, 1200) == at_shaft
    assert largest(1900, 1900) != at_shaft, "full load depends on the speed: the search finds it"


def test_the_final_check_holds_the_battery_to_the_watt():
    """At the discharge and charge limits exactly the command holds, one watt beyond
    it does not; with the limits below the auxiliary load the machines get 0 W plus the
    margin (the same integer arithmetic as tests/test_safety_kills.py)."""
    from test_safety_kills import RPM, first_torque, fw_elec_w, fw_tol_w

    dis, chg = 4000 - AUX_W, 4000 + AUX_W
    at = first_torque(lambda p: p == dis + fw_tol_w(p), RPM, range(100, 1500))
    over = first_torque(lambda p: p > dis + fw_tol_w(p), RPM, range(at + 1, 1500))
    inp = {"tm_spd_rpm": RPM, "p_dis_max_hW": 40, "p_chg_max_hW": 40}
    assert holds(released_layer(), inp, {"tm_trq_dNm": at}) and not holds(released_layer(), inp, {"tm_trq_dNm": over})
    at = first_torque(lambda p: p == -(chg + fw_tol_w(p)), RPM, range(-100, -30000, -1))
    over = first_torque(lambda p: p < -(chg + fw_tol_w(p)), RPM, range(at - 1, -30000, -1))
    assert holds(released_layer(), inp, {"tm_trq_dNm": at}) and not holds(released_layer(), inp, {"tm_trq_dNm": over})
    low = {"tm_spd_rpm": RPM, "p_dis_max_hW": 20}  # 2 kW < the 3 kW auxiliary load
    at = first_torque(lambda p: p == fw_tol_w(p), RPM, range(10, 3000))
    over = first_torque(lambda p: p == fw_tol_w(p) + 1, RPM, range(at, 3000))
    assert holds(released_layer(), low, {"tm_trq_dNm": at}) and not holds(released_layer(), low, {"tm_trq_dNm": over})
    n_eng, lost = 1010, {"eng_spd_rpm": 1010, "valid": LOST["bms_lim"]}
    over = first_torque(lambda p: p == fw_tol_w(p) + 1, n_eng, range(1, 3000))
    apu = {"eng_on": 1, "eng_spd_req_rpm": n_eng}
    assert holds(released_layer(), lost, dict(apu, isg_trq_dNm=over - 1))
    assert not holds(released_layer(), lost, dict(apu, isg_trq_dNm=over))
    hi, lo = fw_elec_w(1, 2000), fw_elec_w(1, 1000)  # the ISG judged at its higher speed
    tm = first_torque(lambda p: p + hi > dis + fw_tol_w(p, hi) and p + lo <= dis + fw_tol_w(p, lo), RPM,
                      range(100, 1500))
    spin = {"tm_spd_rpm": RPM, "eng_spd_rpm": 1000, "p_dis_max_hW": 40}
    assert not holds(released_layer(), spin, {"tm_trq_dNm": tm, "isg_trq_dNm": 1, "eng_on": 1, "eng_spd_req_rpm": 2000})


def test_the_final_check_judges_the_apu_engine_at_its_own_speed_and_charge_at_the_worse_speed():
    """Clutch open: the engine's full load is read at the ECU's speed, not the shaft's
    (mutant: the shaft's speed always); and the charge side judges a generating ISG at
    the higher of its measured speed and set-point (mutant: the lower)."""
    from test_safety_kills import first_torque, fw_elec_w, fw_tol_w

    wide = {"isg_trq_gen_max_dNm": 9000, "p_dis_max_hW": 60000, "p_chg_max_hW": 60000}
    apu = {"eng_on": 1, "eng_trq_dNm": 7000, "isg_trq_dNm": -7000, "eng_spd_req_rpm": 1500}
    # full load 823 Nm at 1500 rpm, 601 Nm at 2100 rpm (test_the_final_check_judges_a_clutched...)
    assert holds(released_layer(), dict(wide, eng_spd_rpm=1500, tm_spd_rpm=2100), apu)
    chg = 4000 + AUX_W
    isg = first_torque(lambda p: p >= -(chg + fw_tol_w(p)), 1500, range(-2000, 0))  # the most at 1500 rpm
    assert fw_elec_w(isg, 1600) < -(chg + fw_tol_w(fw_elec_w(isg, 1600))), "over the limit at 1600 rpm"
    inp = {"eng_spd_rpm": 1500, "tm_spd_rpm": 0, "p_chg_max_hW": 40}
    cmd = {"eng_on": 1, "eng_trq_dNm": -isg, "isg_trq_dNm": isg}
    assert holds(released_layer(), inp, dict(cmd, eng_spd_req_rpm=1500))
    assert not holds(released_layer(), inp, dict(cmd, eng_spd_req_rpm=1600)), "spinning up: judged at 1600 rpm"


def test_the_final_check_with_lost_battery_limits_allows_the_margin_and_not_one_watt_more():
    from test_safety_kills import RPM, first_torque, fw_tol_w

    lost = {"tm_spd_rpm": RPM, "valid": LOST["bms_lim"]}
    at = first_torque(lambda p: p == -fw_tol_w(p), RPM, range(-10, -3000, -1))
    over = first_torque(lambda p: p == -fw_tol_w(p) - 1, RPM, range(at, -3000, -1))
    assert holds(released_layer(), lost, {"tm_trq_dNm": at})
    assert not holds(released_layer(), lost, {"tm_trq_dNm": over})
