"""Closed-loop runs: outputs, bus modes, interruption."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest

from pyhil.report.compare import compare
from pyhil.report.run import write_report
from pyhil.rig.cycles import Cycle, load_cycle
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario
from pyhil.rig.trace import TRACE_FIELDS

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_KEYS = {"distance_km", "fuel_L", "fuel_L_per_100km", "elec_kWh", "elec_kWh_per_100km", "soc_initial_pct",
                "soc_final_pct", "soc_min_pct", "soc_max_pct", "mode_switches", "v_err_max_kmh", "v_err_rms_kmh",
                "engine_on_s", "engine_points_in_optimal_area_pct", "bus_load_avg_pct", "bus_load_peak_pct",
                "error_frames", "sim_s", "wall_s", "complete"}


def short(seconds: float = 300.0):
    sc = load_scenario(ROOT / "scenarios" / "demo_short.toml")
    c = load_cycle("ccbc")
    keep = c.time_s <= seconds
    return replace(sc, cycle=Cycle("ccbc-head", c.time_s[keep], c.speed_kmh[keep]))


@pytest.fixture(scope="module")
def runs(tmp_path_factory, lib):
    out = {}
    for bus in ("ideal", "sim"):
        d = tmp_path_factory.mktemp(bus)
        out[bus] = (d, Loop(short(), bus, lib=lib).run(d))
    return out


def test_outputs_written(runs):
    for bus, (d, _res) in runs.items():
        s = json.loads((d / "summary.json").read_text())
        assert set(s) >= SUMMARY_KEYS and s["complete"] and s["bus"] == bus
        rows = list(csv.DictReader((d / "trace.csv").open()))
        assert tuple(rows[0]) == TRACE_FIELDS
        assert len(rows) == pytest.approx(300 * 10, abs=2), "10 Hz"
        assert s["mode_switches"][0]["from"] == "EV" and s["mode_switches"][0]["to"] == "CD"
        assert s["v_err_rms_kmh"] < 1.0 and s["v_err_max_kmh"] < 3.0
        # Distance from the trace agrees with the summary.
        v = [float(r["v_kmh"]) for r in rows]
        assert sum(v) / 3.6 * 0.1 / 1000 == pytest.approx(s["distance_km"], rel=0.01)
        report = write_report(d)
        assert report.is_file() and (d / "velocity.png").stat().st_size > 10_000


def test_sim_bus_statistics(runs):
    _, res = runs["sim"]
    b = res.bus_stats
    assert b["error_frames"] == 0
    assert b["frames_per_s_avg"] == pytest.approx(920, abs=1), "9 rig messages + 4 controller messages"
    assert 15.0 < b["load_avg_pct"] <= b["load_peak_pct"] <= 22.9, "exact stuffing, under the worst case"
    for s in b["per_id"].values():
        assert s["mean_ms"] == pytest.approx(s["dbc_cycle_ms"], abs=0.01)
        assert s["max_ms"] - s["min_ms"] < 2.5, "arbitration jitter only"


def test_ideal_and_sim_agree(runs):
    r = compare(runs["ideal"][0], runs["sim"][0], samples=4000, seed=1)
    assert r["max_err_mps"] < 0.1071, "no worse than the paper's CANoe/Simulink difference"
    assert r["r"] > 0.98


def test_interrupted_run_leaves_valid_partial_output(tmp_path, lib):
    loop = Loop(short(), "ideal", lib=lib)

    def stop(t):
        if t >= 50.0:
            raise KeyboardInterrupt

    res = loop.run(tmp_path, progress=stop)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and 49.0 <= s["sim_s"] <= 51.0
    rows = list(csv.DictReader((tmp_path / "trace.csv").open()))
    assert rows and float(rows[-1]["t_s"]) <= 51.0
    assert res.summary == s


def test_runs_are_deterministic(tmp_path, lib, runs):
    res = Loop(short(), "sim", lib=lib).run(tmp_path)
    a = {k: v for k, v in res.summary.items() if k != "wall_s"}
    b = {k: v for k, v in runs["sim"][1].summary.items() if k != "wall_s"}
    assert a == b
