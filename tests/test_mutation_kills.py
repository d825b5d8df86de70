"""Rules at their exact thresholds and in the corners that `make mutation` showed
untested (docs/mutation.md): each test names the mutants of the strategy
(vcu_energy.c, vcu_split.c) that it kills.

Every drive starts with the pedals released and a charge event is a single step at
standstill, so the tests hold for a controller that demands both (issue 8, section 1).
"""

from __future__ import annotations

import ctypes as C
from dataclasses import replace

import pytest
from conftest import settle
from test_rules import CASES as RULE_CASES
from test_rules import inputs_for as rule_inputs

from pyhil.controller import SRC_ALL, Fault, Inputs, Src, Vcu
from pyhil.controller import EnergyMode as EM
from pyhil.controller import SeriesSub as SS
from pyhil.controller import WorkMode as WM

RPM_PER_KMH = 30.47  # VCU_MAP_RPM_PER_KMH_X1000 / 1000


def at(v_kmh: float, **kw: float) -> Inputs:
    """Inputs at a vehicle speed, the motor's speed consistent with it (the engine's:
    the binding's ideal sensor)."""
    return Inputs(veh_spd_kmh=v_kmh, tm_spd_rpm=v_kmh * RPM_PER_KMH, **kw)


def start(vcu: Vcu, soc: float, v_kmh: float = 0.0, steps: int = 10) -> None:
    """Power up at a SoC and speed with the pedals released."""
    settle(vcu, at(v_kmh, soc_pct=soc), steps)


def enter(vcu: Vcu, inp: Inputs, steps: int = 150):
    """From released pedals at the same state to `inp`, held until settled."""
    settle(vcu, replace(inp, acc_pedal_pct=0.0, brk_pedal_pct=0.0), 3)
    return settle(vcu, inp, steps)


# ---------------------------------------------------------------- energy modes (Fig. 6)

@pytest.mark.parametrize(("soc", "expected"), [(65.01, EM.EV), (65.0, EM.CD), (30.0, EM.CD), (29.99, EM.CS)])
def test_charge_event_sets_the_mode_from_soc(vcu, soc, expected):
    """vcu_energy_initial through a charge event, in the task of the event itself
    (kills vcu_energy.c #2-#10)."""
    start(vcu, 50.0)
    settle(vcu, at(0, soc_pct=soc), 8)  # a jump is accepted once confirmed
    modes = [vcu.step(at(0, soc_pct=soc, charge_event=True)).energy_mode]
    modes += [vcu.step(at(0, soc_pct=soc)).energy_mode for _ in range(3)]
    assert modes == [expected] * 4, f"charge at SoC {soc}"


@pytest.mark.parametrize(("soc", "expected"), [(30.0, EM.CD), (29.99, EM.CS)])
def test_ev_leaves_straight_to_cs_below_soc_cs(vcu, soc, expected):
    """EV -> CS in one task when the SoC is already below SoC_CS, never through CD (the
    issue's EV-to-CS path rewritten to EV-to-CD: vcu_energy.c #22; its boundary #24)."""
    start(vcu, 80.0)
    assert vcu.step(at(0, soc_pct=80.0)).energy_mode == EM.EV
    modes = [vcu.step(at(0, soc_pct=soc)).energy_mode for _ in range(8)]
    left = modes.index(next(m for m in modes if m != EM.EV))
    assert modes[left:] == [expected] * (8 - left), modes


# ---------------------------------------------------------------- clutch and demand

def test_clutch_opening_and_regen_hold_thresholds_are_inclusive(vcu):
    """Open below 38 km/h, not at it; the braking hold lasts down to 20 km/h inclusive
    (the issue's clutch-opening `>=` -> `>`: vcu_energy.c #55; hold: #52)."""
    start(vcu, 50.0, 45.0)
    assert enter(vcu, at(45.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    assert settle(vcu, at(38.0, soc_pct=50, acc_pedal_pct=5), 3).clutch_closed
    assert not settle(vcu, at(37.99, soc_pct=50, acc_pedal_pct=5), 3).clutch_closed

    start(vcu, 50.0, 45.0)
    assert enter(vcu, at(45.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    assert settle(vcu, at(20.0, soc_pct=50, brk_pedal_pct=10), 20).clutch_closed
    assert not settle(vcu, at(19.99, soc_pct=50, brk_pedal_pct=10), 3).clutch_closed


def test_clutch_stays_closed_up_to_the_engine_maximum_speed(vcu):
    """Open above the engine's maximum speed (eng_spd_max_rpm, 2050), not at it
    (vcu_energy.c: vcu_clutch_next)."""
    top = vcu.calib.eng_spd_max_rpm
    v_max = top / RPM_PER_KMH
    start(vcu, 50.0, 50.0)
    assert enter(vcu, at(50.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    inp = Inputs(soc_pct=50, veh_spd_kmh=v_max, tm_spd_rpm=top, acc_pedal_pct=5)
    assert settle(vcu, inp, 3).clutch_closed
    assert not settle(vcu, replace(inp, tm_spd_rpm=top + 1), 3).clutch_closed


def test_pedals_at_the_deadband_give_no_demand(vcu):
    """0.5 % is inside the dead band of either pedal (vcu_energy.c #65, #69, #70)."""
    start(vcu, 50.0, 30.0)
    assert enter(vcu, at(30.0, soc_pct=50, brk_pedal_pct=0.5), 20).td_Nm == 0
    assert enter(vcu, at(30.0, soc_pct=50, acc_pedal_pct=0.5), 20).td_Nm == 0
    assert enter(vcu, at(30.0, soc_pct=50, brk_pedal_pct=0.6), 20).td_Nm < 0
    assert enter(vcu, at(30.0, soc_pct=50, acc_pedal_pct=0.6), 20).td_Nm > 0


@pytest.mark.parametrize("v_kmh", [0.0, 25.0, 60.0])
def test_full_accelerator_demands_the_motor_peak_torque(vcu, area, v_kmh):
    """Paper eq. 4: Td = acc x Ttot(n); at full pedal exactly the drive motor's peak
    torque at the shaft speed, from the motor's data, to the table's 0.1 Nm (plus the
    table's linear interpolation between its 60 rpm points: 0.5 Nm) (vcu_energy.c #72:
    the per-mille scale off by one)."""
    start(vcu, 80.0, v_kmh)
    o = enter(vcu, at(v_kmh, soc_pct=80, acc_pedal_pct=100.0), 30)
    n = round(v_kmh * RPM_PER_KMH)
    assert o.td_Nm == pytest.approx(area.tm.max_torque(n), abs=0.5)


def test_the_demand_filter_ramps_drive_and_passes_decreases_and_braking(vcu):
    """td_slew (100 Nm per 10 ms) on a rising drive demand, from 0; a lower demand and
    braking at once (vcu_step.c: demand_filter, its `target <= 0` branch and the ramp)."""
    start(vcu, 80.0)
    vcu.step(at(0, soc_pct=80))
    tds = [vcu.step(at(0, soc_pct=80, acc_pedal_pct=100.0)).td_Nm for _ in range(15)]
    assert tds == [100.0 * k for k in range(1, 14)] + [1337.9, 1337.9]
    assert vcu.step(at(0, soc_pct=80, acc_pedal_pct=50.0)).td_Nm == pytest.approx(1337.9 / 2, abs=0.1)
    assert vcu.step(at(0, soc_pct=80, brk_pedal_pct=100.0)).td_Nm == -6700.0


def test_a_lost_pedal_frame_holds_the_last_brake_reading(vcu):
    """DRV_Pedal lost while braking at 30 %: the last valid brake reading is held, not
    the stale (here released) value of the input (vcu_step.c: supervise_brake)."""
    start(vcu, 50.0, 30.0)
    braking = enter(vcu, at(30.0, soc_pct=50, brk_pedal_pct=30.0), 20)
    lost = at(30.0, soc_pct=50, valid=SRC_ALL & ~Src.PEDAL)
    for _ in range(5):
        o = vcu.step(lost)
        assert o.fault_flags & Fault.PEDAL_LOST and o.td_Nm == braking.td_Nm < 0


# ---------------------------------------------------------------- the split (vcu_split.c)

def test_launch_from_standstill(vcu):
    """At 0 rpm no power flows: only the torque caps apply (vcu_split.c #14); with no
    discharge allowance at all (the BMS limit equal to the auxiliary load) no drive
    torque, even at standstill (#10)."""
    start(vcu, 50.0)
    o = enter(vcu, at(0, soc_pct=50, acc_pedal_pct=50))
    assert o.work_mode == WM.PURE_ELECTRIC and o.tm_trq_Nm > 500
    assert not o.eng_on
    start(vcu, 50.0)
    o = enter(vcu, at(0, soc_pct=50, acc_pedal_pct=50, p_dis_max_kW=3.0))
    assert o.td_Nm > 500 and o.tm_trq_Nm == 0


def test_regen_fades_in_with_speed(vcu):
    """Between regen_v_min (3 km/h) and regen_v_full (8 km/h) the regenerative share
    rises linearly: half of the demand at 5.5 km/h (vcu_split.c #138, #142-#144)."""
    start(vcu, 50.0, 5.5)
    o = enter(vcu, at(5.5, soc_pct=50, brk_pedal_pct=10))
    assert o.work_mode == WM.REGEN_LOW
    assert -o.tm_trq_Nm == pytest.approx(0.5 * -o.td_Nm, abs=2.0)


def test_regen_fades_out_with_the_brake_pedal(vcu):
    """Between 60 % and 90 % pedal the regenerative share falls linearly to 0; at 90 %
    and above friction brakes alone (vcu_split.c #145, #149-#157, #160)."""
    start(vcu, 50.0, 25.0)
    o = enter(vcu, at(25.0, soc_pct=50, brk_pedal_pct=88))
    demand = -o.td_Nm
    assert -o.tm_trq_Nm == pytest.approx(demand * (900 - 880) / 300, abs=2.0)
    o = enter(vcu, at(25.0, soc_pct=50, brk_pedal_pct=95))
    assert o.work_mode == WM.FRICTION_BRAKE and o.tm_trq_Nm == 0
    assert o.brk_fric_wheel_Nm > 0


def test_engine_flag_follows_engine_torque(vcu):
    """eng_on only when the engine gives torque (vcu_split.c #224)."""
    start(vcu, 50.0, 25.0)
    o = enter(vcu, at(25.0, soc_pct=50, acc_pedal_pct=30))
    assert o.work_mode == WM.PURE_ELECTRIC and o.eng_trq_Nm == 0 and not o.eng_on


def test_parallel_with_the_motor_limited(vcu, area):
    """Above the area with the motor limited, the engine adds up to its full load
    (driving priority: vcu_split.c #43); with no motor torque at all the mode is
    engine-direct, not parallel (#48, #49)."""
    v = 50.0
    n = area.rpm(v)
    td = area.te_max(n) + 300.0
    acc = 100.0 * td / area.tm.max_torque(n)
    start(vcu, 50.0, v)
    o = enter(vcu, at(v, soc_pct=50, acc_pedal_pct=acc, tm_trq_mot_max_Nm=100.0))
    assert o.work_mode == WM.PARALLEL
    assert o.tm_trq_Nm == pytest.approx(100.0, abs=0.2)
    assert o.eng_trq_Nm == pytest.approx(o.td_Nm - 100.0, abs=2.0)
    assert o.eng_trq_Nm > area.te_max(n) + 100.0
    start(vcu, 50.0, v)
    o = enter(vcu, at(v, soc_pct=50, acc_pedal_pct=acc, tm_trq_mot_max_Nm=0.0))
    assert o.work_mode == WM.ENGINE_DIRECT and o.tm_trq_Nm == 0


def cs_at(vcu: Vcu, soc: float, v_kmh: float) -> None:
    """Into CS at 29.9 %, then the SoC moved to `soc` (CS holds up to 31 %)."""
    start(vcu, 29.9, v_kmh)
    settle(vcu, at(v_kmh, soc_pct=soc), 8)


def test_charge_band_includes_soc_cs(vcu, area):
    """SoC exactly 30 % is in the charging band of CS (the paper's 29-30 %), at low
    speed (series: vcu_split.c #98) and at high speed (#210)."""
    cs_at(vcu, 30.0, 25.0)
    td = 400.0
    o = enter(vcu, at(25.0, soc_pct=30.0, acc_pedal_pct=100 * td / area.tm.max_torque(area.rpm(25.0))))
    assert (o.energy_mode, o.work_mode, o.series_sub) == (EM.CS, WM.SERIES, SS.APU_CHARGE)
    v = 50.0
    n = area.rpm(v)
    cs_at(vcu, 30.0, v)
    td = 0.5 * (area.te_min(n) + area.te_max(n))
    o = enter(vcu, at(v, soc_pct=30.0, acc_pedal_pct=100 * td / area.tm.max_torque(n)))
    assert (o.energy_mode, o.work_mode) == (EM.CS, WM.ENGINE_DIRECT_CHARGE)


def test_cs_charge_without_the_isg(vcu, area):
    """CS at high speed in the charging band, the ISG unable to generate: the engine
    drives alone, no charging torque (vcu_split.c #73, #74, #27)."""
    v = 50.0
    n = area.rpm(v)
    td = 0.5 * (area.te_min(n) + area.te_max(n))
    cs_at(vcu, 29.5, v)
    o = enter(vcu, at(v, soc_pct=29.5, acc_pedal_pct=100 * td / area.tm.max_torque(n), isg_trq_gen_max_Nm=0.0))
    assert o.work_mode == WM.ENGINE_DIRECT
    assert o.isg_trq_Nm == 0 and o.eng_trq_Nm == pytest.approx(td, abs=2.0)


def test_series_charge_limited_by_the_bms(vcu, area):
    """Series at the APU's maximum: with the BMS charge allowance smaller than the APU's
    surplus, the APU gives the motor's demand plus the allowance (vcu_split.c #106-#111)."""
    v = 25.0
    n = area.rpm(v)
    td = 300.0
    acc = 100 * td / area.tm.max_torque(n)
    cs_at(vcu, 29.5, v)
    free = enter(vcu, at(v, soc_pct=29.5, acc_pedal_pct=acc))
    assert (free.work_mode, free.series_sub) == (WM.SERIES, SS.APU_CHARGE)
    cs_at(vcu, 29.5, v)
    # p_chg_max 2 kW: with the 3 kW auxiliary load the machines may charge 5 kW
    o = enter(vcu, at(v, soc_pct=29.5, acc_pedal_pct=acc, p_chg_max_kW=2.0))
    assert (o.work_mode, o.series_sub) == (WM.SERIES, SS.APU_CHARGE)
    w = n * 3.141592653589793 / 30
    p_dem_kw = o.tm_trq_Nm * w / 0.90 / 1e3
    p_apu_kw = -o.isg_trq_Nm * o.eng_spd_req_rpm * 3.141592653589793 / 30 / 1e3
    assert o.eng_trq_Nm < free.eng_trq_Nm
    assert p_apu_kw == pytest.approx(p_dem_kw + 5.0, rel=0.15)


def test_cs_with_the_engine_lost_drives_electric(vcu, area):
    """CS at low speed with the engine's frame lost: no series mode, the drive motor
    alone (vcu_split.c #215, #218, #222)."""
    v = 25.0
    cs_at(vcu, 29.5, v)
    o = enter(vcu, at(v, soc_pct=29.5, acc_pedal_pct=20, valid=SRC_ALL & ~Src.ENG))
    assert o.energy_mode == EM.CS and o.work_mode == WM.PURE_ELECTRIC
    assert o.tm_trq_Nm > 0 and o.eng_trq_Nm == 0 and o.isg_trq_Nm == 0


def test_series_when_the_bms_takes_no_charge(lib, area):
    """No auxiliary load and a charge limit of 0: the APU follows the motor's demand
    exactly, it does not charge (vcu_split.c #107, #109, #110)."""
    cal = Vcu.default_calib(lib)
    cal.aux_pwr_hW = 0
    vcu = Vcu(lib, cal)
    v = 25.0
    acc = 100 * 300.0 / area.tm.max_torque(area.rpm(v))
    cs_at(vcu, 29.5, v)
    o = enter(vcu, at(v, soc_pct=29.5, acc_pedal_pct=acc, p_chg_max_kW=0.0))
    assert (o.work_mode, o.series_sub) == (WM.SERIES, SS.APU_DIRECT)


def test_engine_joins_at_exactly_its_minimum_speed(vcu, area):
    """Clutch closed, CD, demand inside the area: at the engine's minimum speed
    (1200 rpm) the engine drives; 1 rpm below, the motor (vcu_split.c #183)."""
    start(vcu, 50.0, 45.0)
    assert enter(vcu, at(45.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    for n, mode in ((1200, WM.ENGINE_DIRECT), (1199, WM.PURE_ELECTRIC)):
        td = 0.5 * (area.te_min(n) + area.te_max(n))
        inp = Inputs(soc_pct=50, veh_spd_kmh=n / RPM_PER_KMH, tm_spd_rpm=n,
                     acc_pedal_pct=100 * td / area.tm.max_torque(n))
        o = settle(vcu, inp, 60)
        assert o.clutch_closed and o.work_mode == mode, n


def trq_for_power_Nm(p_w: int, n_rpm: int) -> float:
    """The controller's own integer power-to-torque step (vcu_trq_from_power_dNm)."""
    return (p_w * 95493 // (n_rpm * 1000)) / 10


def test_battery_power_limits_are_met_to_the_watt(vcu):
    """Drive at the discharge limit and regenerate at the charge limit with the 90 %
    electric efficiency, not 1 % off (vcu_split.c #22, #23); the 3 kW auxiliary load
    counts in both."""
    n = 762
    v = n / RPM_PER_KMH  # 25 km/h: clutch open
    start(vcu, 50.0, v)
    o = enter(vcu, Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=n, acc_pedal_pct=60,
                          p_dis_max_kW=30.0))
    assert o.work_mode == WM.PURE_ELECTRIC and o.td_Nm > o.tm_trq_Nm + 50
    assert o.tm_trq_Nm == pytest.approx(trq_for_power_Nm((30000 - 3000) * 90 // 100, n), abs=0.15)
    o = enter(vcu, Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=n, brk_pedal_pct=20,
                          p_chg_max_kW=10.0))
    assert o.work_mode == WM.REGEN_LOW
    assert -o.tm_trq_Nm == pytest.approx(trq_for_power_Nm((10000 + 3000) * 100 // 90, n), abs=0.15)


def test_cs_charge_torque_is_the_charge_power(vcu, area):
    """CS 29-30 % at high speed with room in the area: the ISG absorbs exactly the
    20 kW charge power through the 90 % efficiency (vcu_split.c #59)."""
    v, n = 50.0, 1523
    td = area.te_min(n) - 60.0  # below the area, td + t_chg inside it
    cs_at(vcu, 29.5, v)
    o = enter(vcu, Inputs(soc_pct=29.5, veh_spd_kmh=v, tm_spd_rpm=n,
                          acc_pedal_pct=100 * td / area.tm.max_torque(n)))
    assert o.work_mode == WM.ENGINE_DIRECT_CHARGE
    t_chg = trq_for_power_Nm(20000 * 100 // 90, n)
    assert area.te_min(n) + 5 < o.td_Nm + t_chg < area.te_max(n) - 5, "the test's premise"
    assert -o.isg_trq_Nm == pytest.approx(t_chg, abs=0.15)


# ---------------------------------------------------------------- the strategy keeps the limits itself

# The safety layer is the backstop, not the strategy's limiter: in every rule case of
# test_rules.py, with each reported limit tight, the strategy's own split is inside the
# limits, so the layer changes nothing (SAFETY_CLAMP clear, no rule hit) on any step.
# A strategy that overshoots a limit is hidden by the layer's repair, so only this sees
# it (vcu_split.c #24: the draw cap computed as a charge cap; #102, #123: the series
# mode's charge and discharge limits).
TIGHT_LIMITS = [{}, {"p_dis_max_kW": 30.0}, {"p_dis_max_kW": 8.0}, {"p_chg_max_kW": 20.0},
                {"p_chg_max_kW": 4.0}, {"tm_trq_mot_max_Nm": 300.0}, {"tm_trq_gen_max_Nm": 200.0},
                {"isg_trq_gen_max_Nm": 150.0}, {"p_dis_max_kW": 8.0, "p_chg_max_kW": 4.0}]


@pytest.mark.parametrize("limits", TIGHT_LIMITS, ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()) or "none")
@pytest.mark.parametrize("case", RULE_CASES, ids=lambda c: c.name)
def test_the_strategy_keeps_the_limits_without_the_safety_layer(vcu, area, case, limits):
    for soc in case.history:
        settle(vcu, Inputs(soc_pct=soc), 5)
    inp, _ = rule_inputs(case, area)
    inp = replace(inp, **limits)
    settle(vcu, inp, 5)
    hits = vcu.safety_hits()
    clamped = [k for k in range(150) if vcu.step(inp).fault_flags & Fault.SAFETY_CLAMP]
    assert not clamped, f"the safety layer repaired steps {clamped[:5]}: {vcu.safety_hits()} (before {hits})"


def series_draw_W(tm_dNm: int, n_rpm: int) -> int:
    """The motor's electric draw in series mode as section 4.3 defines it (T w / eta,
    eta 90 %), in the controller's units: whole watts, truncated."""
    return tm_dNm * n_rpm * 10472 // 1_000_000 * 100 // 90


def test_the_apu_limits_are_sharp_thresholds_of_the_motor_draw(vcu, area):
    """Series at 30.5 % SoC (no charge band): the APU gives the motor's draw between its
    limits (20 and 45 kW: APU_DIRECT), its lower limit below (APU_CHARGE), its maximum
    above with the battery adding (APU_PLUS_BATT). Pedal steps of 0.1 % move the draw by
    about 70 W at 15 km/h, so a sweep of +-400 W puts points on both sides of each limit
    and right next to it: a limit or a draw off by 1 % is seen (vcu_split.c #6, #77,
    #78)."""
    v = 15.0
    n = round(v * RPM_PER_KMH)
    ttot = area.tm.max_torque(n)
    seen = set()
    for limit_W in (20_000, 45_000):
        pml0 = round(1000 * limit_W * 0.9 / (n * 3.141592653589793 / 30) / ttot)
        for pml in range(pml0 - 6, pml0 + 7):
            cs_at(vcu, 30.5, v)
            o = enter(vcu, Inputs(soc_pct=30.5, veh_spd_kmh=v, tm_spd_rpm=n, acc_pedal_pct=pml / 10), 40)
            assert o.work_mode == WM.SERIES
            p_W = series_draw_W(round(o.tm_trq_Nm * 10), n)
            if abs(p_W - limit_W) <= 2:
                continue  # at the limit to the watt: either side is right
            expected = (SS.APU_CHARGE if p_W < 20_000 else SS.APU_PLUS_BATT if p_W > 45_000 else SS.APU_DIRECT)
            assert o.series_sub == expected, f"draw {p_W} W"
            seen.add((limit_W, p_W > limit_W))
    assert len(seen) == 4, "the sweep did not reach both sides of both limits"


def no_repair(o) -> bool:
    return not o.fault_flags & Fault.SAFETY_CLAMP


def test_series_start_spins_the_engine_up_without_fuel(vcu, area):
    """CS at low speed with the engine standing (ECU 0 rpm): the strategy itself asks
    for no engine or ISG torque, only the APU set-point and eng_on (the ISG's speed
    control cranks it), so the safety layer has nothing to cut (vcu_split.c #175, #233,
    #235: series torques while the engine does not turn, which only the layer's repair
    hid)."""
    cs_at(vcu, 29.5, 15.0)
    for _ in range(20):
        o = vcu.step(at(15.0, soc_pct=29.5, acc_pedal_pct=20, eng_spd_rpm=0))
        assert o.work_mode == WM.PURE_ELECTRIC and o.eng_on and o.eng_spd_req_rpm > 0
        assert o.eng_trq_Nm == 0 and o.isg_trq_Nm == 0 and o.tm_trq_Nm > 0 and no_repair(o)


@pytest.mark.parametrize("lost", ["ENG", "ISG"])
def test_cs_with_the_engine_side_lost_proposes_no_series(vcu, lost):
    """The strategy, not only the layer, leaves the APU off when the engine or the ISG
    is lost (vcu_split.c #229: series with the engine not allowed)."""
    cs_at(vcu, 29.5, 15.0)
    for _ in range(30):
        o = vcu.step(at(15.0, soc_pct=29.5, acc_pedal_pct=20, valid=SRC_ALL & ~Src[lost]))
    assert o.work_mode == WM.PURE_ELECTRIC and o.eng_trq_Nm == 0 and o.isg_trq_Nm == 0 and no_repair(o)


def test_coasting_is_driving_not_braking(vcu):
    """Zero demand (no pedal) takes the driving rules, not the braking path: in CS at
    low speed the APU keeps charging at its lower limit (series, APU_CHARGE), in CD the
    drive motor idles (PURE_ELECTRIC); no friction brake either way (vcu_split.c #198,
    #200: `td < 0` as `td <= 0`). The paper's braking rules are for a pressed brake."""
    cs_at(vcu, 29.5, 15.0)
    o = settle(vcu, at(15.0, soc_pct=29.5), 60)
    assert (o.work_mode, o.series_sub) == (WM.SERIES, SS.APU_CHARGE) and o.td_Nm == 0
    assert o.eng_trq_Nm > 0 and o.brk_fric_wheel_Nm == 0 and no_repair(o)
    start(vcu, 50.0, 25.0)
    o = settle(vcu, at(25.0, soc_pct=50), 60)
    assert o.work_mode == WM.PURE_ELECTRIC and o.tm_trq_Nm == 0 and o.brk_fric_wheel_Nm == 0


# ---------------------------------------------------------------- SoC supervision (vcu_step.c)

# docs/faults.md: a SoC step larger than soc_jump_max (2.00 %) is held until
# soc_jump_confirm_frames (5) consistent frames confirm it; 100.00 % is in range. One
# signal-level step is one BMS frame here.

def soc_steps(vcu: Vcu, socs: list[float], **kw) -> list[tuple[float, bool]]:
    """(SoC the rules used, SOC_JUMP flagged) after each step."""
    out = []
    for soc in socs:
        o = vcu.step(at(0, soc_pct=soc, **kw))
        out.append((o.soc_used_pct, bool(o.fault_flags & Fault.SOC_JUMP)))
    return out


def test_soc_of_100_percent_is_in_range(vcu):
    """The DBC's and the check's maximum itself is valid (vcu_step.c #32)."""
    start(vcu, 99.0)
    o = vcu.step(at(0, soc_pct=100.0))
    assert o.soc_used_pct == 100.0 and not o.fault_flags & Fault.SIGNAL_RANGE
    o = vcu.step(at(0, soc_pct=100.01))
    assert o.soc_used_pct == 100.0 and o.fault_flags & Fault.SIGNAL_RANGE


def test_lost_bms_keeps_the_last_accepted_soc(vcu):
    """With BMS_Status lost, a different value in the (stale) input is not taken
    (vcu_step.c #26)."""
    start(vcu, 50.0)
    assert soc_steps(vcu, [41.0] * 3, valid=SRC_ALL & ~Src.BMS) == [(50.0, False)] * 3


def test_a_soc_step_of_exactly_the_limit_is_taken_at_once(vcu):
    """2.00 % is not a jump, 2.01 % is (vcu_step.c #43)."""
    start(vcu, 50.0)
    assert soc_steps(vcu, [52.0]) == [(52.0, False)]
    assert soc_steps(vcu, [54.01]) == [(52.0, True)]


def test_a_jump_is_confirmed_on_exactly_the_fifth_frame(vcu):
    """Held for 4 frames, taken with the 5th (vcu_step.c #65)."""
    start(vcu, 50.0)
    assert soc_steps(vcu, [60.0] * 6) == [(50.0, True)] * 4 + [(60.0, False)] * 2


def test_an_interrupted_jump_starts_its_count_again(vcu):
    """3 frames of a jump, one normal frame, then the jump again needs all 5 frames
    (vcu_step.c #46, #47: the count reset by an accepted value)."""
    start(vcu, 50.0)
    got = soc_steps(vcu, [60.0] * 3 + [50.5] + [60.0] * 5)
    assert got == [(50.0, True)] * 3 + [(50.5, False)] + [(50.5, True)] * 4 + [(60.0, False)]


def test_alternating_jump_targets_are_never_confirmed(vcu):
    """A jump is confirmed only by frames consistent with each other: 60 % and 70 % in
    turn never are (vcu_step.c #51); a candidate drifting by exactly the limit still is
    consistent (#52)."""
    start(vcu, 50.0)
    assert soc_steps(vcu, [60.0, 70.0] * 5) == [(50.0, True)] * 10
    start(vcu, 50.0)
    assert soc_steps(vcu, [60.0, 62.0, 60.0, 62.0, 60.0]) == [(50.0, True)] * 4 + [(60.0, False)]


@pytest.mark.parametrize(("soc", "expected"), [(80.0, EM.EV), (50.0, EM.CD), (20.0, EM.CS)])
def test_the_first_soc_sets_the_energy_mode_even_in_safe_stop(vcu, soc, expected):
    """Power up with the drive motor lost: safe stop from the first task, where the
    energy rules do not run, yet the mode reported is the one the first accepted SoC
    gives (Fig. 6), not the reset value EV (vcu_step.c #71, #75)."""
    vcu.reset()
    o = vcu.step(at(0, soc_pct=soc, valid=SRC_ALL & ~Src.TM))
    assert o.fault_flags & Fault.SAFE_STOP and o.energy_mode == expected


def test_wheel_speed_range_ends_at_the_dbc_maximum(vcu):
    """150.00 km/h (CHS_Speed's maximum) is in range, 150.01 km/h is not (vcu_step.c
    #87)."""
    start(vcu, 50.0, 150.0)
    assert not vcu.step(at(150.0, soc_pct=50)).fault_flags & Fault.SIGNAL_RANGE
    o = vcu.step(Inputs(soc_pct=50, veh_spd_kmh=150.01, tm_spd_rpm=150.0 * RPM_PER_KMH))
    assert o.fault_flags & Fault.SIGNAL_RANGE


def test_an_out_of_range_wheel_speed_is_replaced_by_the_motors(vcu):
    """Wheel speed 200 km/h (out of range) with the motor at 5.5 km/h: the rules use the
    motor's speed from the first such frame, so regeneration stays at half of the
    demand as at 5.5 km/h; the plausibility check would only replace it after its
    debounce (vcu_step.c #90)."""
    start(vcu, 50.0, 5.5)
    enter(vcu, at(5.5, soc_pct=50, brk_pedal_pct=10))
    for _ in range(3):
        o = vcu.step(Inputs(soc_pct=50, veh_spd_kmh=200.0, tm_spd_rpm=5.5 * RPM_PER_KMH, brk_pedal_pct=10))
        assert o.fault_flags & Fault.SIGNAL_RANGE and o.work_mode == WM.REGEN_LOW
        assert -o.tm_trq_Nm == pytest.approx(0.5 * -o.td_Nm, abs=2.0)


def test_speed_plausibility_threshold_and_sources(vcu):
    """Wheel and motor speed 5.00 km/h apart agree, 5.01 km/h apart disagree (after the
    debounce of 10 steps: vcu_step.c #101). The motor's 1000 rpm read as 32.81 km/h in
    the controller's units (100000 / 30470 c01kmh per rpm, truncated). With the wheel
    speed lost, its stale value is not compared (#96): lost, not implausible."""
    motor_kmh = 32.81
    start(vcu, 50.0, motor_kmh)
    for wheel, flagged in ((motor_kmh + 5.00, False), (motor_kmh + 5.01, True)):
        inp = Inputs(soc_pct=50, veh_spd_kmh=wheel, tm_spd_rpm=1000)
        flags = [bool(vcu.step(inp).fault_flags & Fault.SPEED_IMPLAUSIBLE) for _ in range(20)]
        assert flags[-1] == flagged, f"wheel {wheel} km/h"
        settle(vcu, at(motor_kmh, soc_pct=50), 30)
    stale = Inputs(soc_pct=50, veh_spd_kmh=60.0, tm_spd_rpm=1000, valid=SRC_ALL & ~Src.SPEED)
    for _ in range(20):
        o = vcu.step(stale)
        assert o.fault_flags & Fault.SPEED_LOST and not o.fault_flags & Fault.SPEED_IMPLAUSIBLE


def test_speed_implausibility_holds_and_recovers_in_the_detection_time(vcu):
    """Implausible for 300 steps stays flagged (the count is capped, it does not wrap);
    agreeing again clears it after three times as many steps as detection took, 30
    (3 up per step off, 1 down per agreeing step: vcu_debounce)."""
    start(vcu, 50.0, 32.81)
    bad = Inputs(soc_pct=50, veh_spd_kmh=60.0, tm_spd_rpm=1000)
    flags = [bool(vcu.step(bad).fault_flags & Fault.SPEED_IMPLAUSIBLE) for _ in range(300)]
    assert flags == [False] * 9 + [True] * 291
    good = Inputs(soc_pct=50, veh_spd_kmh=32.81, tm_spd_rpm=1000)
    flags = [bool(vcu.step(good).fault_flags & Fault.SPEED_IMPLAUSIBLE) for _ in range(32)]
    assert flags == [True] * 29 + [False] * 3


def test_pedal_range_ends_at_100_percent_and_the_brake_is_clamped(vcu):
    """100.0 % of either pedal is in range, 100.1 % is not; a brake reading above 100 %
    demands the full braking torque, not more (vcu_step.c: supervise_brake)."""
    start(vcu, 50.0, 30.0)
    full = enter(vcu, at(30.0, soc_pct=50, brk_pedal_pct=100.0), 5)
    assert not full.fault_flags & Fault.SIGNAL_RANGE
    over = vcu.step(at(30.0, soc_pct=50, brk_pedal_pct=100.1))
    assert over.fault_flags & Fault.SIGNAL_RANGE and over.td_Nm == full.td_Nm == -6700.0
    o = enter(vcu, at(30.0, soc_pct=50, acc_pedal_pct=100.0), 5)
    assert not o.fault_flags & Fault.SIGNAL_RANGE


def test_a_charge_counts_only_fresh_and_below_the_standstill_speed(vcu):
    """A charge event explains a SoC step (taken at once) only from a fresh pedal frame
    (vcu_step.c #158: a lost frame's stale flag) and below charge_spd_max, 0.50 km/h
    exclusive (#171)."""
    def charge(v_kmh: float, **kw):
        start(vcu, 50.0, v_kmh)
        o = vcu.step(Inputs(soc_pct=80.0, veh_spd_kmh=v_kmh, tm_spd_rpm=v_kmh * RPM_PER_KMH, charge_event=True, **kw))
        return o.soc_used_pct

    assert charge(0.0) == 80.0
    assert charge(0.0, valid=SRC_ALL & ~Src.PEDAL) == 50.0
    assert charge(0.49) == 80.0
    assert charge(0.50) == 50.0


@pytest.mark.parametrize("lost", ["TM", "BMS"])
def test_safe_stop_is_the_strategys_own(vcu, lost):
    """Motor or battery lost while braking at 30 % in CD at 50 km/h, clutch closed: the
    strategy's safe stop itself opens the clutch and gives the whole demand to the
    friction brake, so the safety layer repairs nothing (vcu_step.c: the safe-stop
    branch, whose clutch and friction lines only the layer's repair hid)."""
    start(vcu, 50.0, 50.0)
    o = enter(vcu, at(50.0, soc_pct=50, brk_pedal_pct=30.0), 20)
    assert o.clutch_closed and o.work_mode == WM.REGEN_HIGH
    for _ in range(5):
        o = vcu.step(at(50.0, soc_pct=50, brk_pedal_pct=30.0, valid=SRC_ALL & ~Src[lost]))
        assert o.work_mode == WM.SAFE and not o.clutch_closed and no_repair(o)
        assert o.tm_trq_Nm == 0 and o.brk_fric_wheel_Nm == pytest.approx(-o.td_Nm * 5.33, rel=0.01)


def test_lost_battery_limits_allow_no_battery_power(vcu):
    """BMS_Limits lost: no drive torque (a torque-cutting fault: the accelerator must be
    released again) and no charge allowance (no regeneration, friction brakes), from the
    strategy itself, not the layer's repair (vcu_step.c: lim_ok)."""
    no_lim = SRC_ALL & ~Src.BMS_LIM
    start(vcu, 50.0, 25.0)
    enter(vcu, at(25.0, soc_pct=50, acc_pedal_pct=30.0), 20)
    o = settle(vcu, at(25.0, soc_pct=50, acc_pedal_pct=30.0, valid=no_lim), 5)
    assert o.fault_flags & Fault.BMS_LIM_LOST and o.tm_trq_Nm == 0 and no_repair(o)
    o = settle(vcu, at(25.0, soc_pct=50, brk_pedal_pct=30.0, valid=no_lim), 5)
    assert o.work_mode == WM.FRICTION_BRAKE and o.tm_trq_Nm == 0 and o.brk_fric_wheel_Nm > 0 and no_repair(o)


def test_coasting_does_not_hold_the_clutch(vcu):
    """The clutch is held closed below 38 km/h (down to 20 km/h) only for braking;
    coasting with no pedal at 30 km/h opens it (vcu_step.c: the braking flag `td < 0`
    passed to the clutch rule)."""
    start(vcu, 50.0, 45.0)
    assert enter(vcu, at(45.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    assert not settle(vcu, at(30.0, soc_pct=50), 3).clutch_closed
    start(vcu, 50.0, 45.0)
    assert enter(vcu, at(45.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    assert settle(vcu, at(30.0, soc_pct=50, brk_pedal_pct=10), 3).clutch_closed


def test_the_strategys_clutch_follows_the_safety_layers(vcu):
    """Clutched at 40 km/h, the engine's speed 400 rpm off the shaft's: after the 10
    steps of the cross-check the layer opens the clutch once; the strategy takes that
    state over (at 40 km/h, below the 42 km/h closing speed, it then keeps the clutch
    open itself), so the layer repairs that one step only (vcu_step.c: the clutch state
    copied back from the layer's command)."""
    start(vcu, 50.0, 45.0)
    assert enter(vcu, at(45.0, soc_pct=50, acc_pedal_pct=5), 20).clutch_closed
    n = round(40.0 * RPM_PER_KMH)
    inp = Inputs(soc_pct=50, veh_spd_kmh=40.0, tm_spd_rpm=n, acc_pedal_pct=5, eng_spd_rpm=n + 400)
    outs = [vcu.step(inp) for _ in range(30)]
    assert [o.clutch_closed for o in outs] == [True] * 9 + [False] * 21
    assert [k for k, o in enumerate(outs) if not no_repair(o)] == [9]


# ---------------------------------------------------------------- frames (vcu_can.c, vcu_e2e.c)

INPUT_IDS = [272, 288, 512, 513, 528, 529, 544, 560, 561]  # the VCU's inputs in pyhil/can/phsb.dbc


def feed(vcu: Vcu, codec, t_ms: int, soc: float = 50.0, v: float = 0.0, acc: float = 0.0,
         charge: int = 0, skip: tuple[str, ...] = ()) -> list[tuple[int, bytes]]:
    """Every input frame due at t_ms (10 ms ones always, 20 ms ones every other), then
    the 10 ms task; the frames the controller sends. Ideal actuators: the machines report
    the last commands as their actual torques, the engine turns with the shaft when the
    clutch is closed, at the APU set-point when running alone."""
    n = round(v * RPM_PER_KMH)
    last = vcu.last_outputs()
    eng_n = n if last.clutch_closed else last.eng_spd_req_rpm if last.eng_on else 0
    frames = {
        "DRV_Pedal": {"acc_pedal_pml": acc, "brk_pedal_pml": 0, "charge_event": charge},
        "CHS_Speed": {"veh_spd_c01kmh": v},
        "TMC_Status": {"tm_spd_rpm": n, "tm_fault": 0, "tm_trq_act_dNm": last.tm_trq_Nm},
        "ISG_Status": {"isg_trq_act_dNm": last.isg_trq_Nm},
        "ECU_Status": {"eng_spd_rpm": eng_n, "eng_trq_act_dNm": last.eng_trq_Nm,
                       "eng_running": int(last.eng_on)},
    }
    if t_ms % 20 == 0:
        frames |= {
            "TMC_Limits": {"tm_trq_mot_max_dNm": 2500, "tm_trq_gen_max_dNm": 2500},
            "ISG_Limits": {"isg_trq_mot_max_dNm": 1000, "isg_trq_gen_max_dNm": 1000},
            "BMS_Status": {"soc_c01pct": soc, "pack_v_dV": 330},
            "BMS_Limits": {"p_dis_max_hW": 150, "p_chg_max_hW": 100},
        }
    for name, sig in frames.items():
        if name not in skip:
            vcu.rx_frame(*codec.encode(name, sig))
    return vcu.task_10ms()


@pytest.fixture
def codec():
    from pyhil.can.codec import FrameCodec

    return FrameCodec()


def test_transmitted_frames_are_sealed_counted_and_timed(lib, codec):
    """Each frame the controller sends is exactly the DBC encoding of what it carries:
    commands with a valid checksum and an alive counter stepping by one, the status frame
    unsealed, every 100 ms exactly (vcu_can.c #139, #145-#153, #163-#170, #183, #184;
    vcu_e2e.c #20-#29). Clutch open and closed, engine off and on."""
    from pyhil.can.e2e import frame_checksum

    vcu = Vcu(lib)
    counters: dict[int, list[int]] = {256: [], 257: []}
    status_at = []
    engine_seen = False
    for k in range(40):
        v, acc = (20.0, 0.0) if k < 3 else (20.0, 20.0) if k < 20 else (50.0, 30.0)
        sent = feed(vcu, codec, 10 * k, v=v, acc=acc)
        assert [fid for fid, _ in sent][:2] == [256, 257]
        out = vcu.last_outputs()
        engine_seen |= out.eng_on
        for fid, data in sent:
            if fid == 768:
                status_at.append(k)
            counter = None
            if fid in counters:
                assert data[-1] == frame_checksum(fid, data), f"checksum of {fid:#x}"
                counter = data[-2] >> 4
                counters[fid].append(counter)
            sig = codec.decode(fid, data)
            name = codec.db.get_message_by_frame_id(fid).name
            assert codec.encode(name, sig, counter=counter) == (fid, data), name
            if fid == 768:
                td = sig["td_Nm"] if "td_Nm" in sig else sig["td_dNm"]  # the field's unit changed
                assert td == pytest.approx(out.td_Nm, abs=1.0)
                assert sig["fault_flags"] == out.fault_flags
        pt = codec.decode(256, dict(sent)[256])
        assert pt["tm_trq_req_dNm"] == pytest.approx(out.tm_trq_Nm, abs=0.05)
        assert pt["eng_on_req"] == out.eng_on and pt["clutch_req"] == out.clutch_closed
    assert engine_seen
    assert status_at == [0, 10, 20, 30]
    for seq in counters.values():
        assert seq == [k % 16 for k in range(40)]


def test_rx_ids_lists_the_input_messages(lib):
    """vcu_rx_ids, the port's receive filter (vcu_can.c #206-#218)."""
    lib.vcu_rx_ids.restype = C.c_uint32
    lib.vcu_rx_ids.argtypes = [C.POINTER(C.c_uint16), C.c_uint32]
    ids = (C.c_uint16 * 16)(*([0xFFFF] * 16))
    assert lib.vcu_rx_ids(ids, 16) == len(INPUT_IDS)
    assert list(ids[:len(INPUT_IDS)]) == INPUT_IDS
    ids = (C.c_uint16 * 16)(*([0xFFFF] * 16))
    assert lib.vcu_rx_ids(ids, 3) == 3
    assert list(ids[:4]) == [*INPUT_IDS[:3], 0xFFFF]


def test_charge_event_from_the_pedal_frame(lib, codec):
    """The charge event travels in DRV_Pedal (vcu_can.c #10): CD at 85 % -> EV."""
    vcu = Vcu(lib)
    t = 0
    for soc in (50.0,) * 10 + (85.0,) * 16:
        feed(vcu, codec, t, soc=soc)
        t += 10
    assert vcu.last_outputs().energy_mode == EM.CD
    feed(vcu, codec, t, soc=85.0, charge=1)
    feed(vcu, codec, t + 10, soc=85.0)
    assert vcu.last_outputs().energy_mode == EM.EV


def test_short_frame_counts_only_as_bad_length(lib, codec):
    """A frame of the wrong length is dropped before any other check (vcu_can.c #59)."""
    vcu = Vcu(lib)
    fid, data = codec.encode("DRV_Pedal", {"acc_pedal_pml": 30, "brk_pedal_pml": 0})
    vcu.rx_frame(fid, data[:-1])
    assert vcu.rx_stats() == {"unknown_id": 0, "bad_length": 1, "bad_e2e": 0}


def test_a_long_silence_stays_lost(lib, codec):
    """Message ages saturate: after 655 s without frames the sources do not come back
    as fresh when a 16-bit age would wrap (vcu_can.c #155)."""
    vcu = Vcu(lib)
    for k in range(5):
        feed(vcu, codec, 10 * k, v=20.0)
    for _ in range(6540):
        vcu.task_10ms_batch()
    for _ in range(40):
        vcu.task_10ms_batch()
        assert vcu.last_outputs().fault_flags & 0x1FF == 0x1FF


def test_init_mid_drive_starts_afresh(lib, area):
    """vcu_init on a used context is the same as a new one (vcu_step.c #1)."""
    used = Vcu(lib)
    start(used, 29.0, 30.0)
    enter(used, at(30.0, soc_pct=29.0, acc_pedal_pct=40), 50)
    used.reset()
    new = Vcu(lib)
    seq = [at(0, soc_pct=60.0)] * 3 + [at(10.0, soc_pct=60.0, acc_pedal_pct=30)] * 20
    assert [used.step(i) for i in seq] == [new.step(i) for i in seq]


def e2e_rejections(vcu: Vcu, codec, counters: list[int]) -> list[bool]:
    """CHS_Speed frames with these alive counters, back to back (no task between, so no
    timeout restarts the sequence): whether each was rejected (bad_e2e counted)."""
    out = []
    for c in counters:
        before = vcu.rx_stats()["bad_e2e"]
        vcu.rx_frame(*codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0}, counter=c))
        out.append(vcu.rx_stats()["bad_e2e"] > before)
    return out


def test_alive_counter_steps_up_to_the_calibrated_maximum(lib, codec):
    """A step of 1 to e2e_max_counter_step (3) is accepted (two frames lost), 4 is not,
    nor 0 (a repeat); modulo 16 (vcu_can.c #92: the step's bound)."""
    vcu = Vcu(lib)
    assert e2e_rejections(vcu, codec, [0, 3, 7, 7, 8, 14, 1]) == [False, False, True, True, False, True, False]


def test_an_authentic_frame_out_of_sequence_resynchronises_the_counter(lib, codec):
    """After a lost burst the sender's counter jumped: that frame is rejected, but being
    authentic (good checksum) it re-synchronises, so the next one in sequence is
    accepted (vcu_can.c #110). A frame with a bad checksum changes nothing."""
    vcu = Vcu(lib)
    assert e2e_rejections(vcu, codec, [0, 1, 2, 9, 10, 11]) == [False, False, False, True, False, False]
    fid, data = codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0}, counter=5)
    before = vcu.rx_stats()["bad_e2e"]
    vcu.rx_frame(fid, data[:-1] + bytes([data[-1] ^ 0xFF]))  # counter 5, checksum wrong
    assert vcu.rx_stats()["bad_e2e"] == before + 1
    assert e2e_rejections(vcu, codec, [12]) == [False], "the foreign frame did not move the counter"


def test_missed_ticks_count_in_time_and_a_huge_overrun_loses_every_source(lib, codec):
    """One missed period ages the timeouts by 10 ms (a 20 ms frame is still fresh after
    it) and moves the 100 ms status schedule on by one slot; 2^32 - 1 missed periods
    lose every source (the product is clamped before it can wrap) (vcu_can.c:
    vcu_tick_missed's clamp and its time)."""
    vcu = Vcu(lib)
    sent = [{fid for fid, _ in feed(vcu, codec, t, soc=50.0)} for t in range(0, 80, 10)]
    assert [0x300 in ids for ids in sent] == [True] + [False] * 7
    assert vcu.tick_missed(1) == 0  # the period of t = 80 ms
    ids = {fid for fid, _ in feed(vcu, codec, 90, soc=50.0)}
    assert 0x300 not in ids, "t = 90 ms"
    ids = {fid for fid, _ in feed(vcu, codec, 100, soc=50.0)}
    assert 0x300 in ids, "t = 100 ms: the status cycle counts the missed period"
    assert not vcu.last_outputs().fault_flags & 0x1FF, "nothing lost after one missed period"
    assert vcu.tick_missed(2**32 - 1) == 0
    vcu.task_10ms()
    assert vcu.last_outputs().fault_flags & 0x1FF == 0x1FF, "a huge overrun loses every source"


def test_status_keeps_its_100_ms_cycle_after_49_7_days(lib, codec):
    """2^32 ms is no multiple of 100: a schedule taken from a free-running millisecond
    count sent VCU_Status and VCU_Diag never again after it wrapped (outside review);
    the phase is kept modulo the cycle."""
    vcu = Vcu(lib)
    uptime_ms = 0
    while uptime_ms < 2**32:
        assert vcu.tick_missed(6554) == 0  # the most one call ages (65.54 s)
        uptime_ms += 65540
    for t in range(0, 300, 10):
        feed(vcu, codec, t, soc=50.0)  # past the jump: every source fresh again
    sent = [{fid for fid, _ in feed(vcu, codec, t, soc=50.0)} for t in range(300, 1300, 10)]
    assert sum(0x300 in ids for ids in sent) == 10, "VCU_Status once in every 10 tasks"
    assert sum(0x301 in ids for ids in sent) == 10, "VCU_Diag with it"


def test_rx_frames_returns_how_many_it_accepted(lib, codec):
    """vcu_rx_frames counts the frames it accepted, not the rejected ones (vcu_can.c:
    the batch's count): 4 good, an unknown identifier, a short frame, a bad checksum;
    the sender's first frame, its counter's reference, before them."""
    vcu = Vcu(lib)
    assert vcu.rx_frames([codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0})]) == 0
    good = [codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0}) for _ in range(4)]
    fid, data = codec.encode("CHS_Speed", {"veh_spd_c01kmh": 0.0})
    bad = [(0x7FF, bytes(8)), (fid, data[:3]), (fid, data[:-1] + bytes([data[-1] ^ 0xFF]))]
    assert vcu.rx_frames(good[:2] + bad + good[2:]) == 4
    assert vcu.rx_stats() == {"unknown_id": 1, "bad_length": 1, "bad_e2e": 1}


def test_tx_frames_stops_at_max(lib):
    """vcu_tx_frames writes at most `max` frames and leaves the rest queued for the next
    call: at t = 0 the task queues 4 (both commands, status, diagnostics); 1 + 2 + 1,
    and nothing is written past each call's room (vcu_can.c: `n < max`)."""
    vcu = Vcu(lib)
    assert lib.vcu_task_10ms(vcu._ctx) == 0
    from pyhil.controller.binding import RawFrame

    frame_size = C.sizeof(RawFrame)  # vcu_frame_t
    got = []
    for room in (1, 2, 3):
        size = frame_size * (room + 1)
        buf = C.create_string_buffer(b"\xAA" * size, size)
        n = lib.vcu_tx_frames(vcu._ctx, buf, room)
        got.append(n)
        assert buf.raw[n * frame_size:] == b"\xAA" * (frame_size * (room + 1 - n)), "written past the room"
    assert got == [1, 2, 1]
