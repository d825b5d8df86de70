"""Rules at their exact thresholds and in the corners that `make mutation` showed
untested (docs/mutation.md): each test names the mutants of the strategy
(vcu_energy.c, vcu_split.c) that it kills.

Every drive starts with the pedals released and a charge event is a single step at
standstill, so the tests hold for a controller that demands both (issue 8, section 1).
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from conftest import settle

from pyhil.binding import EnergyMode as EM
from pyhil.binding import Inputs, Vcu
from pyhil.binding import SeriesSub as SS
from pyhil.binding import WorkMode as WM

RPM_PER_KMH = 30.47  # VCU_MAP_RPM_PER_KMH_X1000 / 1000


def at(v_kmh: float, **kw: float) -> Inputs:
    """Inputs at a vehicle speed, the shaft speeds consistent with it."""
    n = v_kmh * RPM_PER_KMH
    return Inputs(veh_spd_kmh=v_kmh, tm_spd_rpm=n, eng_spd_rpm=n, **kw)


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
    """Open above the engine's maximum speed, not at it (vcu_energy.c #42)."""
    v_max = 2100 / RPM_PER_KMH
    start(vcu, 50.0, 50.0)
    assert enter(vcu, at(50.0, soc_pct=50, acc_pedal_pct=5), 5).clutch_closed
    inp = Inputs(soc_pct=50, veh_spd_kmh=v_max, tm_spd_rpm=2100, eng_spd_rpm=2100, acc_pedal_pct=5)
    assert settle(vcu, inp, 3).clutch_closed
    assert not settle(vcu, replace(inp, tm_spd_rpm=2101, eng_spd_rpm=2101), 3).clutch_closed


def test_pedals_at_the_deadband_give_no_demand(vcu):
    """0.5 % is inside the dead band of either pedal (vcu_energy.c #65, #69, #70)."""
    start(vcu, 50.0, 30.0)
    assert enter(vcu, at(30.0, soc_pct=50, brk_pedal_pct=0.5), 20).td_Nm == 0
    assert enter(vcu, at(30.0, soc_pct=50, acc_pedal_pct=0.5), 20).td_Nm == 0
    assert enter(vcu, at(30.0, soc_pct=50, brk_pedal_pct=0.6), 20).td_Nm < 0
    assert enter(vcu, at(30.0, soc_pct=50, acc_pedal_pct=0.6), 20).td_Nm > 0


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
    from pyhil.binding import SRC_ALL, Src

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
        inp = Inputs(soc_pct=50, veh_spd_kmh=n / RPM_PER_KMH, tm_spd_rpm=n, eng_spd_rpm=n,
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
    o = enter(vcu, Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=n, eng_spd_rpm=n, acc_pedal_pct=60,
                          p_dis_max_kW=30.0))
    assert o.work_mode == WM.PURE_ELECTRIC and o.td_Nm > o.tm_trq_Nm + 50
    assert o.tm_trq_Nm == pytest.approx(trq_for_power_Nm((30000 - 3000) * 90 // 100, n), abs=0.15)
    o = enter(vcu, Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=n, eng_spd_rpm=n, brk_pedal_pct=20,
                          p_chg_max_kW=10.0))
    assert o.work_mode == WM.REGEN_LOW
    assert -o.tm_trq_Nm == pytest.approx(trq_for_power_Nm((10000 + 3000) * 100 // 90, n), abs=0.15)


def test_cs_charge_torque_is_the_charge_power(vcu, area):
    """CS 29-30 % at high speed with room in the area: the ISG absorbs exactly the
    20 kW charge power through the 90 % efficiency (vcu_split.c #59)."""
    v, n = 50.0, 1523
    td = area.te_min(n) - 60.0  # below the area, td + t_chg inside it
    cs_at(vcu, 29.5, v)
    o = enter(vcu, Inputs(soc_pct=29.5, veh_spd_kmh=v, tm_spd_rpm=n, eng_spd_rpm=n,
                          acc_pedal_pct=100 * td / area.tm.max_torque(n)))
    assert o.work_mode == WM.ENGINE_DIRECT_CHARGE
    t_chg = trq_for_power_Nm(20000 * 100 // 90, n)
    assert area.te_min(n) + 5 < o.td_Nm + t_chg < area.te_max(n) - 5, "the test's premise"
    assert -o.isg_trq_Nm == pytest.approx(t_chg, abs=0.15)
