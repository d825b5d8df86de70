"""The whole plant (pyhil/plant/powertrain.py) against physics worked out here: energy
balances over many steps, braking through the driveline efficiency, the clutch, the
engine's speed and fuel, the battery's power. Expectations from the parameters and
first principles, not from the plant's code."""

from __future__ import annotations

import math

import pytest

from pyhil.plant.params import G_MPS2, Params
from pyhil.plant.powertrain import Commands, Plant
from pyhil.plant.vehicle import Longitudinal

P = Params()
V = P.vehicle
MASS = 13100.0
ETA_T = V.driveline_eff  # 0.93
RPM_PER_MPS = V.final_drive_ratio / V.wheel_radius_m * 30 / math.pi
DT = 0.01


def plant(v_kmh: float, soc: float = 0.5) -> Plant:
    p = Plant(P, MASS, 0.0, soc, None)
    p.body.v_mps = v_kmh / 3.6
    return p


def road_N(v: float) -> float:
    """Rolling resistance and drag on the level (paper eq. 16-17)."""
    return V.rolling_coeff * MASS * G_MPS2 + V.drag_coeff * V.frontal_area_m2 * (v * 3.6) ** 2 / 21.15


def run(p: Plant, cmd: Commands, steps: int) -> dict[str, float]:
    """Integrate the energies of `steps` steps: at the shaft (from the plant's delivered
    torques and the shaft speed), against the road, and the kinetic energy's change."""
    inertia = V.rotating_mass_factor * MASS
    e0 = 0.5 * inertia * p.body.v_mps ** 2
    shaft = road = batt = 0.0
    for _ in range(steps):
        v0 = p.body.v_mps
        w0 = v0 * RPM_PER_MPS * math.pi / 30
        p.step(cmd, DT)
        v1 = p.body.v_mps
        vm = 0.5 * (v0 + v1)
        trq = p.tm_trq_Nm + (p.eng_trq_Nm + p.isg_trq_Nm if p.clutch else 0.0)
        shaft += trq * w0 * DT  # the torque acts over the step at the step's start speed
        road += road_N(vm) * vm * DT
        batt += p.batt_W * DT
    return {"kinetic": 0.5 * inertia * p.body.v_mps ** 2 - e0, "shaft": shaft, "road": road, "batt": batt}


def test_driving_the_wheels_get_the_shaft_energy_less_the_driveline_loss():
    p = plant(30.0)
    e = run(p, Commands(tm_trq_Nm=600.0), 300)
    assert e["kinetic"] > 0
    assert e["kinetic"] + e["road"] == pytest.approx(ETA_T * e["shaft"], rel=5e-3)


def test_braking_the_shaft_gets_the_wheel_energy_less_the_driveline_loss():
    """Regeneration: what the wheels give up (kinetic energy beyond what the road takes)
    reaches the drive motor's shaft through the driveline, less its losses: shaft = eta x
    wheels. Multiplying instead of dividing by eta in braking gives the shaft more energy
    than the wheels lost."""
    p = plant(50.0)
    e = run(p, Commands(tm_trq_Nm=-500.0), 300)
    wheels = -(e["kinetic"] + e["road"])  # > 0: given up by the bus beyond the road's share
    assert wheels > 0 and e["shaft"] < 0
    assert -e["shaft"] == pytest.approx(ETA_T * wheels, rel=5e-3)
    assert -e["shaft"] < wheels, "no driveline returns more than it receives"


def test_regenerative_deceleration_by_hand():
    """One step at 50 km/h with -500 Nm at the motor: the wheel force is -500 x 5.33 /
    0.464 / 0.93 (the wheels drive the shaft, losses on the way), plus the road load."""
    body = Longitudinal(V, MASS)
    body.v_mps = 50 / 3.6
    a = body.step(-500.0, 0.0, DT)
    f_wheel = -500.0 * 5.33 / 0.464 / 0.93
    f_road = 0.009 * MASS * G_MPS2 + 0.65 * 7.5 * 50 ** 2 / 21.15
    assert a == pytest.approx((f_wheel - f_road) / (1.08 * MASS), rel=1e-9)
    assert body.drive_force_N(-500.0) == pytest.approx(f_wheel, rel=1e-12)
    assert body.drive_force_N(500.0) == pytest.approx(500.0 * 5.33 / 0.464 * 0.93, rel=1e-12)


def test_battery_power_is_the_machines_electric_power_plus_auxiliaries():
    """Motoring, the drive motor draws more than it delivers at its shaft (the map's
    efficiency, 0.5..1); the 3 kW auxiliaries always."""
    p = plant(40.0)
    e = run(p, Commands(tm_trq_Nm=400.0), 200)
    aux = V.aux_load_kW * 1e3 * 200 * DT
    mech = e["shaft"]
    assert mech < e["batt"] - aux < mech / 0.5
    p = plant(40.0)
    e = run(p, Commands(tm_trq_Nm=-400.0), 200)
    gen = e["batt"] - aux  # negative: charging
    assert e["shaft"] * 1.0 < gen < e["shaft"] * 0.5, "charging: less than the shaft gives"
    p = plant(0.0)
    e = run(p, Commands(), 100)
    assert e["batt"] == pytest.approx(aux / 2, rel=1e-12), "standing 100 steps: the auxiliaries only"


def test_soc_follows_the_charge_drawn():
    """Eq. 13 over the run: the charge out of the pack is the SoC drop times the
    capacity (discharge efficiency 1)."""
    p = plant(40.0, soc=0.6)
    amp_s = 0.0
    for _ in range(500):
        p.step(Commands(tm_trq_Nm=500.0), DT)
        amp_s += p.battery.current_A * DT
    assert amp_s > 0
    assert 0.6 - p.battery.soc == pytest.approx(amp_s / (72.0 * 3600.0), rel=1e-9)


def test_the_clutch_puts_engine_and_isg_on_the_shaft():
    """Closed, 300 Nm of engine less 100 Nm of ISG drive the bus as 200 Nm of drive
    motor would; open, they do not drive it at all."""
    a, b = plant(50.0), plant(50.0)
    a.step(Commands(eng_trq_Nm=300.0, isg_trq_Nm=-100.0, eng_on=True, clutch=True), DT)
    b.step(Commands(tm_trq_Nm=200.0), DT)
    assert a.body.v_mps == pytest.approx(b.body.v_mps, rel=1e-12)
    assert a.eng_spd_rpm == pytest.approx(50 / 3.6 * RPM_PER_MPS), "clutched: the shaft's speed"
    c, d = plant(50.0), plant(50.0)
    c.step(Commands(eng_trq_Nm=300.0, isg_trq_Nm=-300.0, eng_on=True, eng_spd_req_rpm=1400.0), DT)
    d.step(Commands(), DT)
    assert c.body.v_mps == pytest.approx(d.body.v_mps, rel=1e-12), "open: the APU drives nothing"
    assert c.eng_spd_rpm == 1400.0, "open and running: the ISG holds the set-point"


def test_series_mode_fuel_and_charge():
    """The APU on its own at 1400 rpm, 300 Nm: fuel from the BSFC map (eq. 5: P x BSFC
    / 3.6e6 g/s), and the ISG charging the battery with what it takes from the engine."""
    p = plant(0.0)
    p.step(Commands(eng_trq_Nm=300.0, isg_trq_Nm=-300.0, eng_on=True, eng_spd_req_rpm=1400.0), 1.0)
    p_mech = 300.0 * 1400 * math.pi / 30
    assert p.fuel_g == pytest.approx(p_mech * p.engine.bsfc(1400.0, 300.0) / 3.6e6, rel=1e-12)
    assert p.fuel_L == pytest.approx(p.fuel_g / 1000 / 0.835, rel=1e-12)
    assert 195 < p.engine.bsfc(1400.0, 300.0) < 260, "a diesel's BSFC"
    charge = p.batt_W - V.aux_load_kW * 1e3
    assert -p_mech < charge < -0.8 * p_mech, "the ISG returns most of the engine's power"


def test_engine_off_or_stalled_delivers_nothing():
    p = plant(20.0)  # clutched at 20 km/h the engine would turn 650 rpm...
    p.step(Commands(eng_trq_Nm=300.0, eng_on=False, clutch=True), DT)
    assert p.eng_trq_Nm == 0.0 and p.fuel_g == 0.0
    p.step(Commands(eng_trq_Nm=-50.0, eng_on=True, eng_spd_req_rpm=1400.0), DT)
    assert p.eng_trq_Nm == 0.0, "an engine does not absorb torque here"


def test_machine_commands_beyond_their_curve_are_cut():
    p = plant(40.0)
    p.step(Commands(tm_trq_Nm=1e5), DT)
    n = 40 / 3.6 * RPM_PER_MPS
    assert 0 < p.tm_trq_Nm == pytest.approx(p.tm.max_torque_Nm(n))
    assert p.tm_trq_Nm < 1500, "a 148 kW motor"
