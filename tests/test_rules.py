"""Table 2 and the rules of sections 4.1-4.3, one representative point per branch.

Expectations are written from the paper's text: which machines run, whether the clutch
is closed, and where the engine's torque must sit relative to the optimal area
[Te_min(n), Te_max(n)], which the test computes itself from the engine map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
from conftest import settle

from pyhil.controller import EnergyMode as EM
from pyhil.controller import Inputs, Vcu
from pyhil.controller import SeriesSub as SS
from pyhil.controller import WorkMode as WM

TOL_NM = 2.0  # fixed-point rounding of tables and torques
ETA = 0.90  # the controller's electric-power estimate (calibration eta_elec_pct)


def w(n_rpm: float) -> float:
    return n_rpm * math.pi / 30.0


@dataclass(frozen=True)
class Case:
    name: str
    soc: float
    v_kmh: float
    demand: str  # "below" / "inside" / "above" the area, or "<n> Nm", "brake <pct>"
    energy: EM
    work: WM
    clutch: bool
    sub: SS = SS.NONE
    history: tuple[float, ...] = ()  # SoC values driven first (e.g. to enter CS)


def inputs_for(case: Case, area) -> tuple[Inputs, float]:
    n = area.rpm(case.v_kmh)
    ttot = area.tm.max_torque(n)
    if case.demand.startswith("brake"):
        return Inputs(soc_pct=case.soc, veh_spd_kmh=case.v_kmh, tm_spd_rpm=n,
                      brk_pedal_pct=float(case.demand.split()[1])), 0.0
    if case.demand == "below":
        td = 0.5 * area.te_min(n)
    elif case.demand == "inside":
        td = 0.5 * (area.te_min(n) + area.te_max(n))
    elif case.demand == "above":
        td = area.te_max(n) + 200.0
    else:
        td = float(case.demand.split()[0])
    return Inputs(soc_pct=case.soc, veh_spd_kmh=case.v_kmh, tm_spd_rpm=n,
                  acc_pedal_pct=100.0 * td / ttot), td


CASES = [
    # 4.1 EV: drive motor only, no regenerative braking, clutch open at any speed.
    Case("EV low speed", 80, 25, "500 Nm", EM.EV, WM.PURE_ELECTRIC, False),
    Case("EV high speed", 80, 50, "inside", EM.EV, WM.PURE_ELECTRIC, False),
    Case("EV braking: friction only", 80, 30, "brake 10", EM.EV, WM.FRICTION_BRAKE, False),
    # 4.2 CD: low speed motor only; high speed below / inside / above the area.
    Case("CD low speed", 50, 25, "400 Nm", EM.CD, WM.PURE_ELECTRIC, False),
    Case("CD high speed below area", 50, 50, "below", EM.CD, WM.PURE_ELECTRIC, True),
    Case("CD high speed inside area", 50, 50, "inside", EM.CD, WM.ENGINE_DIRECT, True),
    Case("CD high speed above area", 50, 50, "above", EM.CD, WM.PARALLEL, True),
    Case("CD high-speed regen", 50, 50, "brake 10", EM.CD, WM.REGEN_HIGH, True),
    Case("CD low-speed regen", 50, 25, "brake 10", EM.CD, WM.REGEN_LOW, False),
    # 4.3 CS low speed: series hybrid.
    Case("CS low demand: APU at lower limit", 29.5, 15, "100 Nm", EM.CS, WM.SERIES, False, SS.APU_CHARGE),
    Case("CS 30-31 %: APU = demand", 30.5, 25, "400 Nm", EM.CS, WM.SERIES, False, SS.APU_DIRECT, (29.5,)),
    Case("CS 29-30 %: APU at maximum", 29.5, 25, "400 Nm", EM.CS, WM.SERIES, False, SS.APU_CHARGE),
    Case("CS demand above APU maximum", 30.5, 25, "900 Nm", EM.CS, WM.SERIES, False, SS.APU_PLUS_BATT, (29.5,)),
    Case("CS low-speed regen", 29.5, 25, "brake 10", EM.CS, WM.REGEN_LOW, False),
    # 4.3 CS high speed: series-parallel.
    Case("CS 30-31 % below area", 30.5, 50, "below", EM.CS, WM.PURE_ELECTRIC, True, history=(29.5,)),
    Case("CS 30-31 % inside area", 30.5, 50, "inside", EM.CS, WM.ENGINE_DIRECT, True, history=(29.5,)),
    Case("CS 30-31 % above area", 30.5, 50, "above", EM.CS, WM.PARALLEL, True, history=(29.5,)),
    Case("CS 29-30 % below area: charge", 29.5, 50, "below", EM.CS, WM.ENGINE_DIRECT_CHARGE, True),
    Case("CS 29-30 % inside area: charge", 29.5, 50, "inside", EM.CS, WM.ENGINE_DIRECT_CHARGE, True),
    Case("CS 29-30 % above area", 29.5, 50, "above", EM.CS, WM.ENGINE_DIRECT, True),
    Case("CS high-speed regen", 29.5, 50, "brake 10", EM.CS, WM.REGEN_HIGH, True),
]


def apu_torque(area, p_kw: float) -> float:
    return area.apu_torque(p_kw)  # the controller's APU table


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_rule(vcu, area, case: Case):
    for soc in case.history:
        settle(vcu, Inputs(soc_pct=soc), 5)
    inp, td = inputs_for(case, area)
    o = settle(vcu, inp, 150)
    n = area.rpm(case.v_kmh)
    assert o.energy_mode == case.energy
    assert o.work_mode == case.work
    assert o.clutch_closed == case.clutch
    assert o.series_sub == case.sub

    # Who may run (Table 2).
    if case.energy != EM.CS:
        assert o.isg_trq_Nm == 0, "the ISG works only in CS"
    if case.energy == EM.EV:
        assert o.eng_trq_Nm == 0 and o.tm_trq_Nm >= 0, "no engine, no regeneration in EV"
    if case.work in (WM.REGEN_LOW, WM.REGEN_HIGH, WM.FRICTION_BRAKE):
        assert o.eng_trq_Nm == 0 and o.isg_trq_Nm == 0
        demand = -o.td_Nm
        regen = -o.tm_trq_Nm
        friction_shaft = o.brk_fric_wheel_Nm / 5.33
        assert regen + friction_shaft == pytest.approx(demand, abs=10.0), "braking demand met"
        assert (regen > 0) == (case.work != WM.FRICTION_BRAKE)
        return

    assert o.td_Nm == pytest.approx(td, abs=TOL_NM)
    if case.work == WM.PURE_ELECTRIC:
        assert o.eng_trq_Nm == 0 and o.tm_trq_Nm == pytest.approx(td, abs=TOL_NM)
    elif case.work == WM.ENGINE_DIRECT and case.demand != "above":
        assert o.tm_trq_Nm == 0 and o.eng_trq_Nm == pytest.approx(td, abs=TOL_NM)
    elif case.work == WM.ENGINE_DIRECT:  # 29-30 %, above the area: engine alone, motor out
        assert o.tm_trq_Nm == 0 and o.isg_trq_Nm == 0
        assert o.eng_trq_Nm >= area.te_max(n) - TOL_NM
    elif case.work == WM.PARALLEL:
        assert o.eng_trq_Nm == pytest.approx(area.te_max(n), abs=TOL_NM)
        assert o.tm_trq_Nm == pytest.approx(td - area.te_max(n), abs=TOL_NM)
    elif case.work == WM.ENGINE_DIRECT_CHARGE:
        assert o.tm_trq_Nm == 0
        assert area.te_min(n) - TOL_NM <= o.eng_trq_Nm <= area.te_max(n) + TOL_NM
        assert o.isg_trq_Nm < 0
        assert o.eng_trq_Nm + o.isg_trq_Nm == pytest.approx(td, abs=TOL_NM), "drive demand met"
        # Charge demand: 20 kW (calibration cs_charge_pwr_hW) unless the area caps it.
        t_chg = 20e3 / ETA / w(n)
        assert o.eng_trq_Nm == pytest.approx(
            min(max(td + t_chg, area.te_min(n)), area.te_max(n)), abs=TOL_NM
        )
    elif case.work == WM.SERIES:
        assert o.tm_trq_Nm == pytest.approx(td, abs=TOL_NM)
        assert o.isg_trq_Nm == pytest.approx(-o.eng_trq_Nm, abs=0.1)
        n_apu = o.eng_spd_req_rpm
        assert area.te_min(n_apu) - TOL_NM <= o.eng_trq_Nm <= area.te_max(n_apu) + TOL_NM
        p_dem_kw = td * w(n) / ETA / 1e3
        expected_p = {
            SS.APU_DIRECT: p_dem_kw,
            SS.APU_PLUS_BATT: 45.0,
            SS.APU_CHARGE: 45.0 if p_dem_kw >= 20.0 else 20.0,
        }[case.sub]
        assert o.eng_trq_Nm == pytest.approx(apu_torque(area, expected_p), abs=3.0)


def test_energy_mode_sequence(vcu):
    """Fig. 6: EV -> CD at 65 %, CD -> CS below 30 %, CS -> CD only above 31 %,
    never back to EV without a charge event."""
    seq = [
        (80, EM.EV), (65.01, EM.EV), (65.0, EM.CD), (70, EM.CD), (64, EM.CD),
        (30.0, EM.CD), (29.99, EM.CS), (30.5, EM.CS), (31.0, EM.CS), (31.01, EM.CD),
        (30.2, EM.CD), (29.9, EM.CS), (85, EM.CD),
    ]
    for soc, expected in seq:
        o = vcu.step(Inputs(soc_pct=soc))
        # SoC jumps over 2 % are confirmed over several frames first.
        o = settle(vcu, Inputs(soc_pct=soc), 6)
        assert o.energy_mode == expected, f"SoC {soc}"
    o = settle(vcu, Inputs(soc_pct=85, charge_event=True), 2)
    assert o.energy_mode == EM.EV


def test_clutch_opens_inside_the_engine_map_and_recloses_100_rpm_below(vcu, area):
    """The clutch opens above eng_spd_max_rpm, 50 rpm inside the full-load map's end
    (2100 rpm: beyond it the engine gives nothing), and closes again only 100 rpm below
    that: at the map's end a bus cruising at 70 km/h ran its engine on and off and was
    stopped by torque monitoring (new-user trial)."""
    top = vcu.calib.eng_spd_max_rpm
    assert top == 2050

    def at(rpm):
        v = rpm / area.rpm(1.0)
        return settle(vcu, Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=rpm, acc_pedal_pct=5.0), 3)

    assert not at(top).clutch_closed, "open, it does not close at the maximum"
    assert at(top - 100).clutch_closed
    assert at(top).clutch_closed, "closed, it holds up to the maximum"
    assert not at(top + 1).clutch_closed
    assert not at(top - 99).clutch_closed, "re-closing waits for 100 rpm below the maximum"
    assert at(top - 100).clutch_closed


def test_a_clutch_window_at_the_calibration_edge_still_closes(lib, area):
    """The narrowest closing window the calibration check lets through (eng_spd_max_rpm
    200 rpm above the shaft speed at v_clutch_on_c01kmh): the clutch closes at the
    window's top, 100 rpm below the maximum, and not a rpm above it."""
    cal = Vcu.default_calib(lib)
    cal.eng_spd_max_rpm = cal.v_clutch_on_c01kmh * 30470 // 100000 + 200
    top = cal.eng_spd_max_rpm - 100

    def closes_at(rpm: int) -> bool:
        v = rpm / area.rpm(1.0)
        inputs = Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=rpm, acc_pedal_pct=5.0)
        return settle(Vcu(lib, calib=cal), inputs, 3).clutch_closed

    assert closes_at(top) and not closes_at(top + 1)


def test_clutch_hysteresis_and_regen_hold(vcu, area):
    def at(v, brk=0.0, acc=5.0):
        return settle(vcu, Inputs(soc_pct=50, veh_spd_kmh=v, tm_spd_rpm=area.rpm(v),
                                  acc_pedal_pct=acc, brk_pedal_pct=brk), 3)

    assert not at(41.9).clutch_closed
    assert at(42.0).clutch_closed
    assert at(38.5).clutch_closed, "hysteresis: stays closed above 38 km/h"
    assert not at(37.9).clutch_closed
    assert not at(41.0).clutch_closed, "re-closing needs 42 km/h again"
    assert at(45).clutch_closed
    assert at(30, brk=10).clutch_closed, "kept closed in high-speed regenerative braking"
    assert not at(19.9, brk=10).clutch_closed
    assert not at(30, brk=10).clutch_closed, "never closes while braking below 42 km/h"
