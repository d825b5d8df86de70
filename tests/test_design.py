"""The controller's design tables against independent expectations: the engine's
optimal area worked out by hand and by an exact method of its own from the raw CSV (not
the fine-grid search of pyhil.design that generates the tables), the APU line against
the plant's own models (the power its ISG delivers, the fuel a brute-force search
finds)."""

from __future__ import annotations

import csv
import itertools
import math

import pytest
from conftest import firmware_tables

from pyhil.design import apu_line, optimal_area
from pyhil.plant.engine import Engine
from pyhil.plant.machine import Machine
from pyhil.plant.maps import DATA_DIR, load_engine, load_motor
from pyhil.plant.params import Params

P = Params()
K = 147.0 / 205.07  # the engine's torque scale: the paper's 147 kW from the map's 205.07 kW
CONTOUR, BAND = 230.0, 1.0  # g/kWh: Te_min on the 230 contour, Te_max within 1 of the minimum
FINE_STEP = 1107.198 * K / 2000  # the generator's torque resolution (its fine grid), Nm
TABLE_TOL = FINE_STEP + 0.05  # plus the tables' 0.1 Nm quantisation
TABLES = firmware_tables()


def raw_rows() -> dict[float, list[tuple[float, float]]]:
    """speed -> [(torque, bsfc)] of the BSFC map, unscaled, as the CSV has them."""
    out: dict[float, list[tuple[float, float]]] = {}
    with (DATA_DIR / "engine_advisor_FC_CI205_ddc_s50_bsfc_map.csv").open() as fh:
        for r in csv.DictReader(fh):
            out.setdefault(float(r["engine_speed_rpm"]), []).append((float(r["torque_Nm"]), float(r["bsfc_g_per_kWh"])))
    return {n: sorted(rows) for n, rows in out.items()}


def raw_full_load(n: float) -> float:
    with (DATA_DIR / "engine_advisor_FC_CI205_ddc_s50_max_torque.csv").open() as fh:
        pts = [(float(r["engine_speed_rpm"]), float(r["max_torque_Nm_derived"])) for r in csv.DictReader(fh)]
    for (n0, t0), (n1, t1) in itertools.pairwise(pts):
        if n0 <= n <= n1:
            return t0 + (t1 - t0) * (n - n0) / (n1 - n0)
    raise AssertionError(n)


def first_crossing(rows: list[tuple[float, float]], level: float) -> float:
    """The lowest torque at which the piecewise-linear BSFC reaches `level` (exact)."""
    (t0, b0), *rest = rows
    if b0 <= level:
        return t0
    for t1, b1 in rest:
        if b1 <= level:
            return t0 + (b0 - level) / (b0 - b1) * (t1 - t0)
        t0, b0 = t1, b1
    raise AssertionError("never reaches the level")


def exact_area(n: float) -> tuple[float, float]:
    """(Te_min, Te_max) at a map speed, scaled to 147 kW, by exact crossings."""
    cap = raw_full_load(n)
    rows = [(t, b) for t, b in raw_rows()[n] if t <= cap]
    lo = first_crossing(rows, CONTOUR)
    hi = first_crossing(rows, min(b for _, b in rows) + BAND)
    return lo * K, max(hi, lo) * K


def table(name: str, x: float) -> float:
    xs, ys = TABLES[name]
    assert x in xs
    return ys[xs.index(x)] / 10


def test_area_at_1200_rpm_worked_by_hand():
    """The 1200 rpm row of the CSV: 242 g/kWh at 123.022 Nm, 220 at 246.044 Nm, so the
    230 contour at 123.022 + 12/22 x 123.022 = 190.125 Nm; its minimum 193.5 g/kWh at
    1107.198 Nm, and 194.5 (minimum + 1) first at 984.176 Nm, a grid point. The full
    load (1204.62 Nm) caps nothing. Scaled by 147/205.07."""
    assert exact_area(1200.0) == pytest.approx((190.125 * K, 984.176 * K), abs=1e-3)
    assert round(190.125 * K, 2) == 136.29
    assert table("eng_te_min", 1200) == pytest.approx(136.29, abs=TABLE_TOL)
    assert table("eng_te_max", 1200) == pytest.approx(705.48, abs=TABLE_TOL)


@pytest.mark.parametrize("n", sorted(raw_rows()))
def test_generated_area_matches_exact_crossings(n):
    lo, hi = exact_area(n)
    assert table("eng_te_min", n) == pytest.approx(lo, abs=TABLE_TOL)
    assert table("eng_te_max", n) == pytest.approx(hi, abs=TABLE_TOL)
    area = optimal_area(load_engine(P), P)
    i = list(area.speed_rpm).index(n)
    # The fine grid finds the first grid point at or past the crossing.
    assert lo - 1e-9 <= area.te_min_Nm[i] <= lo + FINE_STEP + 1e-9
    assert hi - 1e-9 <= area.te_max_Nm[i] <= hi + FINE_STEP + 1e-9


def test_area_inside_full_load_and_ordered():
    for n in sorted(raw_rows()):
        lo, hi = table("eng_te_min", n), table("eng_te_max", n)
        assert 0 < lo <= hi <= raw_full_load(n) * K


def test_full_load_table_is_the_scaled_curve():
    xs, ys = TABLES["eng_full"]
    for n, y in zip(xs, ys, strict=True):
        assert y / 10 == pytest.approx(raw_full_load(n) * K, abs=0.05)


# --------------------------------------------------------------------------- APU line

ENGINE = Engine(load_engine(P), P.fuel)
ISG = Machine(load_motor("isg", P))
AREA = optimal_area(load_engine(P), P)
LINE = apu_line(load_engine(P), load_motor("isg", P), AREA, 20.0, 45.0)


def delivered_kW(n: float, t_engine: float) -> float:
    """What the plant's ISG puts on the DC bus absorbing the engine's torque."""
    return -ISG.elec_power_W(-t_engine, n) / 1e3


def test_each_apu_point_delivers_its_power_in_the_plant():
    """The line was designed with a nearest-row ISG efficiency the plant does not use:
    its top points delivered 0.1 % less than their power in the plant."""
    for p, n, t in zip(LINE.power_kW, LINE.speed_rpm, LINE.torque_Nm, strict=True):
        assert delivered_kW(n, t) == pytest.approx(p, rel=3e-4), f"{p:.2f} kW at {n:.0f} rpm"


def test_the_apu_table_is_the_line():
    for name, values, scale in (("apu_spd", LINE.speed_rpm, 1), ("apu_trq", LINE.torque_Nm, 10)):
        xs, ys = TABLES[name]
        assert xs == [round(p * 10) for p in LINE.power_kW]
        assert ys == [round(v * scale) for v in values]


def torque_for(p_kw: float, n: float) -> float | None:
    """The engine torque at which the plant's ISG delivers p_kw at speed n (bisection on
    the plant's own model), None beyond the ISG's torque."""
    lo, hi = 0.0, ISG.max_torque_Nm(n)
    if delivered_kW(n, hi) < p_kw:
        return None
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if delivered_kW(n, mid) < p_kw else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("k", range(len(LINE.power_kW)))
def test_apu_points_burn_no_more_than_a_brute_force_search(k):
    """Every 5 rpm, the exact torque for the power, inside the optimal area: the least
    fuel the plant's engine can deliver that power with."""
    p = float(LINE.power_kW[k])
    best = math.inf
    for n in range(int(AREA.speed_rpm[0]), int(AREA.speed_rpm[-1]) + 1, 5):
        t = torque_for(p, n)
        if t is None or not AREA.te_min(n) <= t <= AREA.te_max(n):
            continue
        best = min(best, ENGINE.fuel_g_per_s(t, n))
    line_fuel = ENGINE.fuel_g_per_s(float(LINE.torque_Nm[k]), float(LINE.speed_rpm[k]))
    assert best < math.inf
    assert line_fuel == pytest.approx(best, rel=5e-3), "within the line's 25 rpm speed grid of the optimum"
    assert line_fuel >= best * (1 - 3e-4), "nothing better than the optimum (bar the power tolerance)"


def test_one_interpolation_reads_the_maps_for_plant_and_design():
    """Plant, design and tables read a map between its points the same way: bilinear
    (between speed rows too; the APU line used the nearest row's efficiency)."""
    emap, isg = load_engine(P), load_motor("isg", P)
    assert Engine(emap, P.fuel).bsfc is emap.bsfc
    assert Machine(isg).eta is isg.eta
    ks, kt = P.scaling.isg_speed_scale, P.scaling.isg_torque_scale
    grid: dict[tuple[float, float], float] = {}
    with (DATA_DIR / "motor_advisor_MC_PM58_efficiency_map.csv").open() as fh:
        for r in csv.DictReader(fh):
            grid[float(r["speed_rpm"]) * ks, float(r["torque_Nm"]) * kt] = float(r["efficiency_fraction"])
    speeds, torques = sorted({n for n, _ in grid}), sorted({t for _, t in grid})
    for n, t in ((1275.0, 333.3), (710.0, 95.0), (1399.9, 12.5)):
        n0 = max(s for s in speeds if s <= n)
        n1 = min(s for s in speeds if s > n)
        t0 = max(x for x in torques if x <= t)
        t1 = min(x for x in torques if x > t)
        fx, fy = (n - n0) / (n1 - n0), (t - t0) / (t1 - t0)
        want = ((1 - fx) * (1 - fy) * grid[n0, t0] + fx * (1 - fy) * grid[n1, t0]
                + (1 - fx) * fy * grid[n0, t1] + fx * fy * grid[n1, t1])
        assert isg.efficiency_at(n, -t) == pytest.approx(want, rel=1e-12), "the design's"
        assert Machine(isg).eta(n, t) == pytest.approx(want, rel=1e-12), "the plant's"
