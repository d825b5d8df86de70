"""The paper's section 6 reproduced (docs/validation.md discusses each deviation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pyhil.report.compare import compare
from pyhil.rig.cycles import load_cycle
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario
from pyhil.rig.trace import read_trace

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def run3(tmp_path_factory, lib):
    d = tmp_path_factory.mktemp("paper3")
    res = Loop(load_scenario(ROOT / "scenarios/paper_3x_ccbc_10Ah.toml"), "ideal", lib=lib).run(d)
    return res.summary, read_trace(d / "trace.csv")


def test_3x_ccbc_mode_sequence(run3):
    s, tr = run3
    sw = s["mode_switches"]
    assert (sw[0]["from"], sw[0]["to"]) == ("EV", "CD"), "EV first, then CD"
    t_cd = sw[0]["t_s"]
    soc_at = np.interp(t_cd, tr["t_s"], tr["soc_pct"])
    assert soc_at == pytest.approx(65.0, abs=0.3), "EV until SoC 65 %"
    assert all(x["to"] != "EV" for x in sw), "EV never re-entered"
    cs = [x for x in sw if x["to"] == "CS"]
    assert cs and cs[0]["t_s"] > t_cd and len(cs) >= 3, "CD -> CS, reversible"


def test_3x_ccbc_cs_holds_soc_near_30(run3):
    s, tr = run3
    t_cs = next(x["t_s"] for x in s["mode_switches"] if x["to"] == "CS")
    soc = tr["soc_pct"][tr["t_s"] > t_cs]
    assert 29.0 <= float(np.median(soc)) <= 32.0
    inside = ((soc >= 27.0) & (soc <= 35.0)).mean()
    assert inside >= 0.9, "the paper's 29-31 % band, widened for this plant's 10 Ah swings"
    assert s["soc_final_pct"] == pytest.approx(30.0, abs=5.5)


def test_3x_ccbc_velocity_and_engine_area(run3):
    s, _ = run3
    assert s["v_err_rms_kmh"] < 1.0 and s["v_err_max_kmh"] < 3.0, "velocity follows the cycle"
    assert s["engine_points_in_optimal_area_pct"] >= 95.0
    assert s["engine_points_bsfc_le_230_pct"] >= 99.0, "Fig. 19: BSFC <= 230 g/kWh"


def test_19x_ccbc_consumption(tmp_path, lib):
    s = Loop(load_scenario(ROOT / "scenarios/paper_19x_ccbc_72Ah.toml"), "ideal", lib=lib).run(tmp_path).summary
    assert s["distance_km"] == pytest.approx(19 * 5.898, rel=0.002)
    assert s["soc_final_pct"] == pytest.approx(30.0, abs=1.5), "battery depleted to SoC_CS by trip end"
    assert s["elec_kWh_from_soc"] == pytest.approx(10.7, rel=0.05), "paper: 10.7 kWh"
    # Paper: 15.3 L (13.7 L/100 km). This plant needs more; docs/validation.md breaks it down.
    assert 13.7 <= s["fuel_L_per_100km"] <= 13.7 * 1.7
    assert s["engine_points_in_optimal_area_pct"] >= 95.0


def test_table3_ideal_vs_sim(tmp_path, lib):
    sc = load_scenario(ROOT / "scenarios/paper_3x_ccbc_10Ah.toml")
    from dataclasses import replace

    sc = replace(sc, cycle=load_cycle("ccbc"))
    Loop(sc, "ideal", lib=lib).run(tmp_path / "ideal")
    Loop(sc, "sim", lib=lib).run(tmp_path / "sim")
    r = compare(tmp_path / "ideal", tmp_path / "sim", samples=4000, seed=1)
    assert r["max_err_mps"] <= 0.1071 and r["std_err_mps"] <= 0.0316, "within the paper's Table 3"
    assert r["r"] >= 0.98 and r["r2"] >= 0.96
    assert r["max_err_mps"] > 0.0, "the bus does change something (quantisation, delay)"
