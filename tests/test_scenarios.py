"""Scenario and cycle files: good ones load, bad ones are refused naming file and field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pyhil.plant.maps import DataFileError
from pyhil.rig.cycles import load_cycle
from pyhil.rig.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.cycle.duration_s > 0


def test_ccbc_matches_its_published_figures():
    c = load_cycle("ccbc")
    assert c.duration_s == 1313 and c.distance_km == pytest.approx(5.898, abs=0.002)
    assert c.speed_kmh.max() == 60.0
    r = c.repeated(3)
    assert r.duration_s == 3 * 1314 - 1 and r.distance_km == pytest.approx(3 * 5.898, abs=0.01)


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = '[cycle]\nname = "ccbc"\n[battery]\nsoc_initial_pct = 50\n'


@pytest.mark.parametrize("text, needle", [
    ("not toml = = =", "not valid TOML"),
    ('[cycle]\nname = "ccbc"\n', "missing section [battery]"),
    (BASE + "[vehicle]\nmass = 3\n", "unknown field 'vehicle.mass'"),
    (BASE + "[run]\nbus = 'canoe'\n", "run.bus"),
    (BASE.replace("50", "150"), "battery.soc_initial_pct"),
    (BASE.replace("50", '"half"'), "battery.soc_initial_pct' has the wrong type"),
    (BASE + "[vehicle]\ngrade_pct = 40\n", "vehicle.grade_pct"),
    ('[cycle]\nname = "nope"\n[battery]\nsoc_initial_pct = 50\n', "cycle.name"),
    ('[cycle]\nname = "ccbc"\npath = "x.csv"\n[battery]\nsoc_initial_pct = 50\n', "exactly one"),
    ("[bogus]\n" + BASE, "unknown section or field 'bogus'"),
])
def test_bad_scenarios(tmp_path, text, needle):
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert str(p) in str(exc.value) and needle in str(exc.value)


@pytest.mark.parametrize("rows, needle", [
    ("0,0\n1,5\n20,5\n", "gap of 19 s"),
    ("0,0\n1,-3\n", "negative speed_kmh"),
    ("0,0\n1,x\n", "not a number"),
    ("0,0\n0,5\n", "increase strictly"),
    ("0,0\n1,500\n", "beyond"),
    ("0,0\n1,2,5\n", ":3: 3 fields, the header has 2"),  # a decimal comma: 2,5 for 2.5
])
def test_bad_cycles_name_file_and_line(tmp_path, rows, needle):
    csv = tmp_path / "c.csv"
    csv.write_text("time_s,speed_kmh\n" + rows)
    with pytest.raises(DataFileError) as exc:
        load_cycle(csv)
    assert f"{csv}:" in str(exc.value) and needle in str(exc.value)


@pytest.mark.parametrize("rows, needle", [
    ("0,0\n\n\n1,-3\n", ":5: negative speed_kmh"),  # blank lines count as lines of the file
    ("0,0\n\n1,2\n\n1,3\n", ":6: time_s must increase"),
])
def test_bad_rows_are_named_by_their_line_in_the_file(tmp_path, rows, needle):
    csv = tmp_path / "c.csv"
    csv.write_text("time_s,speed_kmh\n" + rows)
    with pytest.raises(DataFileError, match=needle):
        load_cycle(csv)


def test_spaces_after_commas_empty_cells_and_folders(tmp_path):
    csv = tmp_path / "c.csv"
    csv.write_text("time_s, speed_kmh\n0, 0\n1, 5\n")
    assert list(load_cycle(csv).speed_kmh) == [0.0, 5.0], "a space after each comma reads as meant"
    csv.write_text("time_s,speed_kmh\n0,0\n1,\n")
    with pytest.raises(DataFileError, match=":3: column 'speed_kmh': empty cell"):
        load_cycle(csv)
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(DataFileError, match="a folder, not a CSV file"):
        load_cycle(tmp_path / "d.csv")
    with pytest.raises(ScenarioError, match="a folder, not a scenario file"):
        load_scenario(tmp_path)


def test_a_semicolon_csv_gets_a_hint(tmp_path):
    csv = tmp_path / "c.csv"
    csv.write_text("time_s;speed_kmh\n0;0\n1;5\n")
    with pytest.raises(DataFileError, match="semicolons: save the CSV comma-separated"):
        load_cycle(csv)


def test_a_cycle_that_begins_at_speed_is_refused(tmp_path):
    """The bus starts at rest: a CSV that begins at 30 km/h would start with a step the
    driver cannot follow (start_s has the same rule)."""
    (tmp_path / "c.csv").write_text("time_s,speed_kmh\n0,30\n1,30\n2,0\n")
    with pytest.raises(ScenarioError, match=r"begins at 30\.0 km/h.*cycle\.start_s"):
        load_scenario(write(tmp_path, '[cycle]\npath = "c.csv"\n[battery]\nsoc_initial_pct = 40\n'))
    (tmp_path / "c.csv").write_text("time_s,speed_kmh\n0,2\n1,30\n2,0\n")
    assert load_scenario(tmp_path / "s.toml").cycle.speed_kmh[0] == 2.0  # at the 2 km/h limit: taken


def test_a_file_name_that_cannot_name_a_scenario_is_refused(tmp_path):
    """Without a name field the file's stem names the scenario (folders, baselines, the
    reports): it obeys the name field's rule."""
    text = '[cycle]\nname = "ccbc"\n[battery]\nsoc_initial_pct = 40\n'
    with pytest.raises(ScenarioError, match="rename the file or give a field name"):
        load_scenario(write(tmp_path, text, "bad name&<x>.toml"))
    assert load_scenario(write(tmp_path, 'name = "ok"\n' + text, "bad name&<x>.toml")).name == "ok"
    assert load_scenario(write(tmp_path, text, "fine-1.0_x.toml")).name == "fine-1.0_x"


def test_cycle_by_path_relative_to_scenario(tmp_path):
    (tmp_path / "c.csv").write_text("time_s,speed_kmh\n0,0\n1,10\n2,10\n3,0\n")
    sc = load_scenario(write(tmp_path, '[cycle]\npath = "c.csv"\nrepetitions = 2\n[battery]\nsoc_initial_pct = 40\n'))
    assert sc.cycle.duration_s == 7.0


def test_cli_reports_bad_scenario_without_traceback(tmp_path):
    p = write(tmp_path, "[cycle]\nname = 3\n")
    r = subprocess.run([sys.executable, "-m", "pyhil", "run", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "cycle.name" in r.stderr
    r = subprocess.run([sys.executable, "-m", "pyhil", "run", str(tmp_path / "none.toml"), "--out", "x"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "not found" in r.stderr


def test_files_with_a_utf8_bom_load(tmp_path):
    """Spreadsheets and Windows editors write a byte-order mark; it was refused."""
    (tmp_path / "c.csv").write_bytes(b"\xef\xbb\xbftime_s,speed_kmh\r\n0,0\r\n1,10\r\n2,0\r\n")
    assert load_cycle(tmp_path / "c.csv").duration_s == 2.0
    p = tmp_path / "s.toml"
    p.write_bytes(b"\xef\xbb\xbf" + b'[cycle]\npath = "c.csv"\n[battery]\nsoc_initial_pct = 40\n')
    assert load_scenario(p).soc_initial_pct == 40.0
