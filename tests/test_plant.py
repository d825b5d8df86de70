"""Plant models against hand-worked physics (paper section 3)."""

from __future__ import annotations

import math

import pytest

from pyhil.plant import maps
from pyhil.plant.battery import Battery
from pyhil.plant.driver import PiDriver
from pyhil.plant.engine import Engine
from pyhil.plant.machine import Machine
from pyhil.plant.params import G_MPS2, Params
from pyhil.plant.vehicle import Longitudinal

P = Params()
V = P.vehicle


def test_coast_down_deceleration():
    body = Longitudinal(V, 13100.0)
    body.v_mps = 50 / 3.6
    a = body.step(0.0, 0.0, 0.01)
    f_roll = 0.009 * 13100 * G_MPS2
    f_aero = 0.65 * 7.5 * 50**2 / 21.15
    assert a == pytest.approx(-(f_roll + f_aero) / (1.08 * 13100), rel=1e-3)  # about -0.124 m/s^2


def test_steady_speed_road_load_power():
    body = Longitudinal(V, 13100.0, grade_pct=2.0)
    v = 40 / 3.6
    alpha = math.atan(0.02)
    f = 0.009 * 13100 * G_MPS2 * math.cos(alpha) + 13100 * G_MPS2 * math.sin(alpha) + 0.65 * 7.5 * 40**2 / 21.15
    # Eq. 19: the shaft must deliver P = v F / eta_t; torque at the shaft speed.
    shaft_rpm = v / 0.464 * 5.33 * 30 / math.pi
    trq = f * v / 0.93 / (shaft_rpm * math.pi / 30)
    body.v_mps = v
    assert body.step(trq, 0.0, 0.01) == pytest.approx(0.0, abs=1e-9)
    # 1157 N rolling + 2570 N grade + 369 N aero = 4096 N at 11.1 m/s: 45.5 kW at the wheels
    assert f * v / 0.93 / 1e3 == pytest.approx(48.9, rel=0.01)  # kW at the shaft


def test_friction_brake_and_standstill_hold():
    body = Longitudinal(V, 13100.0, grade_pct=3.0)
    body.v_mps = 0.0
    assert body.step(0.0, 20000.0, 0.01) == 0.0 and body.v_mps == 0.0, "brakes hold on the grade"
    body.v_mps = 10.0
    a = body.step(0.0, 0.464 * 13100 * 1.08 * 2.0, 0.01)
    assert a < -2.0, "2 m/s^2 of friction braking plus road load"


def test_battery_current_from_quadratic():
    bat = Battery(maps.load_cell(), P.pack, soc=0.5)
    voc, r = bat.voc_V, bat.rdis_ohm
    assert voc == pytest.approx(100 * 3.3080, rel=1e-4)  # 100 cells at the 50 % OCV
    i, limited = bat.current_for_power(50e3)
    assert not limited
    assert i == pytest.approx((voc - math.sqrt(voc**2 - 4 * r * 50e3)) / (2 * r))
    assert voc * i - i * i * r == pytest.approx(50e3, rel=1e-9), "eq. 10: terminal power"
    i_chg, _ = bat.current_for_power(-30e3)
    assert i_chg < 0


def test_soc_change_with_coulomb_efficiency():
    bat = Battery(maps.load_cell(), P.pack, soc=0.5)
    voc, r = bat.voc_V, bat.rdis_ohm
    p_100A = voc * 100 - 100**2 * r  # the power that draws 100 A
    for _ in range(3600):
        bat.step(p_100A, 0.01)
    assert bat.soc == pytest.approx(0.5 - 1.0 / 72.0, abs=2e-5), "1 Ah of 72 Ah out"
    bat2 = Battery(maps.load_cell(), P.pack, soc=0.5)
    rc = bat2.rchg_ohm
    p_chg = -(voc * 100 + 100**2 * rc)  # the power that pushes 100 A in
    for _ in range(3600):
        bat2.step(p_chg, 0.01)
    assert bat2.soc == pytest.approx(0.5 + 0.9 / 72.0, abs=2e-5), "eta 0.9 charging"


def test_capacity_override_changes_soc_bookkeeping_only():
    a = Battery(maps.load_cell(), P.pack, soc=0.5)
    b = Battery(maps.load_cell(), P.pack, soc=0.5, capacity_Ah=10.0)
    assert a.rdis_ohm == b.rdis_ohm and a.power_limits_W() == b.power_limits_W()
    a.step(20e3, 1.0)
    b.step(20e3, 1.0)
    assert (0.5 - b.soc) == pytest.approx((0.5 - a.soc) * 7.2, rel=1e-6)


def test_fuel_rate_at_a_map_point():
    eng = Engine(maps.load_engine(P), P.fuel)
    k = 147.0 / 205.07
    t = 369.066 * k  # a grid point of the scaled map: 1500 rpm, BSFC 207 g/kWh
    p_W = t * 1500 * math.pi / 30
    assert eng.fuel_g_per_s(t, 1500) == pytest.approx(p_W * 207.0 / 3.6e6, rel=1e-9)
    assert eng.efficiency(t, 1500) == pytest.approx(3.6e6 / (207.0 * 42.6e6) * 1000, rel=1e-9)
    assert eng.torque_Nm(2000.0, 1500, True) == pytest.approx(1148.84 * k, rel=1e-4), "full load"
    assert eng.torque_Nm(300.0, 1500, False) == 0.0


@pytest.mark.parametrize("which", ["tm", "isg"])
def test_machine_power_quadrants(which):
    mm = maps.load_motor(which, P)
    m = Machine(mm)
    n, t = 1000.0, 200.0
    w = n * math.pi / 30
    eta = m.eta(n, t)
    assert 0.5 < eta < 1.0
    assert m.elec_power_W(t, n) == pytest.approx(t * w / eta), "motoring: P = T w / eta"
    assert m.elec_power_W(-t, n) == pytest.approx(-t * w * eta), "generating: P = T w eta (mirrored map)"
    lim = m.max_torque_Nm(n)
    assert m.torque_Nm(1e6, n) == lim and m.torque_Nm(-1e6, n) == -lim


def test_scaled_peak_powers_match_the_paper():
    tm = maps.load_motor("tm", P)
    isg = maps.load_motor("isg", P)
    p_tm = max(n * t for n, t in zip(tm.max_speed_rpm, tm.max_torque_Nm, strict=True)) * math.pi / 30e3
    p_isg = max(n * t for n, t in zip(isg.max_speed_rpm, isg.max_torque_Nm, strict=True)) * math.pi / 30e3
    eng = maps.load_engine(P)
    p_eng = max(n * t for n, t in zip(eng.full_load_speed_rpm, eng.full_load_torque_Nm, strict=True)) * math.pi / 30e3
    assert p_tm == pytest.approx(148.0, rel=0.01)
    assert p_isg == pytest.approx(60.0, rel=0.01)
    assert p_eng == pytest.approx(147.0, rel=0.01)


def test_driver_anti_windup_and_range():
    d = PiDriver()
    for _ in range(100000):  # a long, unreachable demand
        acc = d.step(20.0, 0.0, 0.0, 0.01)
    assert acc == 1.0
    assert abs(d.ki * d.integral) <= d.full_scale + 1e-9, "integral frozen at the pedal's full scale"
    assert d.step(0.0, 20.0, 0.0, 0.01) < 1.0, "recovers at once when the error reverses"


def test_uniform_grid_interpolation_equals_the_search():
    import random

    from pyhil.plant.interp import Lut2

    m = maps.load_motor("tm", P)
    fast = Lut2(m.speed_rpm, m.torque_Nm, m.efficiency)
    slow = Lut2(m.speed_rpm, m.torque_Nm, m.efficiency)
    slow._uniform = False
    assert fast._uniform
    rng = random.Random(3)
    for _ in range(5000):
        x, y = rng.uniform(-100, 3000), rng.uniform(-50, 1600)
        assert fast(x, y) == pytest.approx(slow(x, y), abs=1e-12)
