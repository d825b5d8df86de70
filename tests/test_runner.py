"""Closed-loop runs: outputs, bus modes, interruption."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from pyhil.can.transport import CanRigError
from pyhil.controller import EnergyMode, WorkMode
from pyhil.report.compare import compare
from pyhil.report.run import write_report
from pyhil.rig.cycles import Cycle, load_cycle
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario
from pyhil.rig.trace import TRACE_FIELDS, read_trace

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_KEYS = {"distance_km", "fuel_L", "fuel_L_per_100km", "elec_kWh", "elec_kWh_per_100km", "soc_initial_pct",
                "soc_final_pct", "soc_min_pct", "soc_max_pct", "mode_switches", "v_err_max_kmh", "v_err_rms_kmh",
                "engine_on_s", "engine_points_in_optimal_area_pct", "bus_load_avg_pct", "bus_load_peak_pct",
                "error_frames", "range_errors", "files", "sim_s", "wall_s", "complete", "behind_3kmh_s",
                "battery_empty_at_s"}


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


def test_the_first_energy_mode_is_the_first_one_decided(tmp_path, lib):
    """On a bus the controller takes each sender from its second frame (the first is
    the counter's reference), so at key-on it waits 20 ms for the SoC in safe stop. Its
    first energy mode is the one it decides then, not the EV it reports before: the
    regression suite read EV -> CD at 0.02 s on every run starting in CD."""
    sc = replace(short(30.0), soc_initial_pct=50.0)
    s = Loop(sc, "sim", lib=lib).run(tmp_path).summary
    assert s["energy_mode_first"] == "CD" and s["mode_switches"] == []


def test_outputs_written(runs):
    for bus, (d, _res) in runs.items():
        s = json.loads((d / "summary.json").read_text())
        assert set(s) >= SUMMARY_KEYS and s["complete"] and s["bus"] == bus
        rows = list(csv.DictReader((d / "trace.csv").open()))
        assert tuple(rows[0]) == TRACE_FIELDS
        assert len(rows) == pytest.approx(300 * 10, abs=2), "10 Hz"
        assert s["mode_switches"][0]["from"] == "EV" and s["mode_switches"][0]["to"] == "CD"
        assert s["v_err_rms_kmh"] < 1.0 and s["v_err_max_kmh"] < 3.0
        assert s["behind_3kmh_s"] == 0 and s["battery_empty_at_s"] is None, "nothing to warn about"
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


def test_trace_format(runs):
    """LF line ends, both modes as names, the first row the initial state at t = 0 s
    (before the first step), a row at t the state at t."""
    for bus, (d, res) in runs.items():
        data = (d / "trace.csv").read_bytes()
        assert b"\r" not in data, "LF line ends"
        rows = list(csv.DictReader(data.decode().splitlines()))
        first = rows[0]
        assert first["t_s"] == "0.00"
        assert float(first["v_kmh"]) == 0.0 and float(first["fuel_L_cum"]) == 0.0
        assert float(first["elec_kWh_cum"]) == 0.0 and float(first["acc_pedal"]) == 0.0
        assert float(first["soc_pct"]) == res.summary["soc_initial_pct"], "the scenario's initial SoC"
        assert (first["energy_mode"], first["work_mode"]) == ("EV", "SAFE"), "before the controller's first step"
        assert [float(r["t_s"]) for r in rows[:50]] == pytest.approx([k / 10 for k in range(50)]), f"{bus}: 10 Hz from 0"
        names = {r["work_mode"] for r in rows}
        assert names <= {m.name for m in WorkMode} and "PURE_ELECTRIC" in names
        assert {r["energy_mode"] for r in rows} <= {m.name for m in EnergyMode}


def test_trace_reads_back_with_names(runs):
    tr = read_trace(runs["ideal"][0] / "trace.csv")
    assert tr["work_mode"][0] == "SAFE" and tr["energy_mode"][0] == "EV"
    assert tr["t_s"][0] == 0.0 and tr["t_s"][1] == pytest.approx(0.1)


def test_trace_with_a_utf8_bom_reads(tmp_path, runs):
    bom = tmp_path / "trace.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + (runs["ideal"][0] / "trace.csv").read_bytes())
    assert read_trace(bom)["t_s"][0] == 0.0


def test_an_ideal_run_after_a_sim_run_reports_no_bus(tmp_path, lib):
    """The ideal run's report picked up the earlier sim run's bus_stats.json."""
    sc = short(10.0)
    Loop(sc, "sim", lib=lib).run(tmp_path)
    write_report(tmp_path)
    assert (tmp_path / "bus_stats.json").is_file() and (tmp_path / "bus_load.png").is_file()
    res = Loop(sc, "ideal", lib=lib).run(tmp_path)
    assert not (tmp_path / "bus_stats.json").exists(), "the earlier run's bus statistics are gone"
    assert not (tmp_path / "report.md").exists(), "so is its report"
    text = write_report(tmp_path).read_text()
    assert "ideal bus" in text and "Bus statistics" not in text and "bus_load.png" not in text
    assert not (tmp_path / "bus_load.png").exists()
    assert res.summary["files"] == ["trace.csv", "summary.json"]


def test_a_report_uses_only_files_its_run_wrote(tmp_path, lib):
    """Even a bus_stats.json put there by hand is not the ideal run's."""
    Loop(short(5.0), "ideal", lib=lib).run(tmp_path)
    (tmp_path / "bus_stats.json").write_text('{"load_avg_pct": 99}')
    assert "Bus statistics" not in write_report(tmp_path).read_text()


def test_a_failed_bus_open_writes_nothing(tmp_path):
    """`--bus nosuch:chan` left a header-only trace.csv; the message names the valid
    python-can interfaces."""
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pyhil", "run", str(ROOT / "scenarios" / "demo_short.toml"),
                        "--bus", "nosuch:chan", "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "nosuch" in r.stderr
    assert "valid interfaces:" in r.stderr and "socketcan" in r.stderr and "virtual" in r.stderr
    assert not out.exists()


def test_a_bus_that_fails_to_open_leaves_the_folder_alone(tmp_path, lib):
    """The interface exists in python-can but not here (no such SocketCAN device, or no
    SocketCAN at all): the run stops before writing anything."""
    out = tmp_path / "out"
    with pytest.raises(CanRigError):
        Loop(short(5.0), "socketcan:nosuchcan0", lib=lib).run(out)
    assert not out.exists() or list(out.iterdir()) == []


def test_range_errors_are_in_the_summary(tmp_path, lib):
    loop = Loop(short(2.0), "sim", lib=lib)
    loop.plant.battery.soc = 2.5  # a BMS reading 250 %
    s = loop.run(tmp_path).summary
    stats = json.loads((tmp_path / "bus_stats.json").read_text())
    assert s["range_errors"] == stats["range_errors"] > 0
    assert "BMS_Status.soc_c01pct" in stats["range_errors_by_signal"]
    assert "range (sent saturated)" in write_report(tmp_path).read_text()
    ideal = Loop(short(2.0), "ideal", lib=lib).run(tmp_path / "i").summary
    assert ideal["range_errors"] is None, "no frames on the ideal bus"


@pytest.mark.parametrize("bus", ["ideal", "sim"])
def test_a_cycle_that_moves_off_at_once_is_driven(tmp_path, lib, bus, monkeypatch):
    """The controller starts waiting for a released accelerator; a PI driver that pressed
    from the first step (a cycle rising from t = 0) never gave it, and the bus stood
    still for the whole run (0 km, exit 0). The driver waits 0.1 s at key-on."""
    (tmp_path / "c.csv").write_text("time_s,speed_kmh\n" + "".join(f"{t},{min(4 * t, 30)}\n" for t in range(12))
                                    + "15,30\n20,15\n25,0\n")
    (tmp_path / "s.toml").write_text('[cycle]\npath = "c.csv"\n[battery]\nsoc_initial_pct = 66\n')
    sc = load_scenario(tmp_path / "s.toml")
    s = Loop(sc, bus, lib=lib).run(tmp_path / "out").summary
    assert s["distance_km"] > 0.04, "the bus drives the ramp"
    assert s["v_err_max_kmh"] < 10.0, "and follows it (a standing bus is 30 km/h behind)"


def test_a_cruise_at_70_km_h_keeps_its_drive(tmp_path):
    """70 km/h turns the shaft at the engine map's last speed, 2100 rpm. With the clutch
    held there the engine gave its torque on one step and none on the next, torque
    monitoring stopped the bus and it coasted to a halt (new-user trial: 18 safety
    monitor violations, 33 km/h behind). Now the clutch opens 50 rpm below and the bus
    cruises: no violation, no safe stop after key-on, within 3 km/h of the cycle."""
    rows = ["time_s,speed_kmh"]
    for t in range(241):
        v = 0.0 if t < 10 else min(70.0, (t - 10) * 1.2) if t < 80 else 70.0 if t < 200 else max(0.0, 70 - (t - 200) * 2.5)
        rows.append(f"{t},{v:.1f}")
    (tmp_path / "c70.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "c70.toml").write_text(
        f'name = "cruise70"\n[cycle]\npath = "{tmp_path / "c70.csv"}"\n[battery]\nsoc_initial_pct = 50\n'
    )
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pyhil", "run", str(tmp_path / "c70.toml"), "--bus", "ideal",
                        "--out", str(out), "--no-report"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["safety_violations"] == 0 and s["v_err_max_kmh"] < 3.0
    with (out / "trace.csv").open() as f:
        assert not any(row["work_mode"] == "SAFE" for row in csv.DictReader(f) if float(row["t_s"]) > 1.0)
