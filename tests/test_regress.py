"""`pyhil regress`: criteria, baselines, JUnit XML and reports, on tiny suites written
here (a 30 s cycle), so that every verdict is known beforehand."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pyhil.cli import main
from pyhil.regress import baseline
from pyhil.regress.suite import first_difference
from pyhil.rig.expect import SIGNAL_TOL, Expect, judge, parse_expect
from pyhil.rig.scenario import ScenarioError

# Rest, 10 s to 30 km/h, cruise, stop: at 1 Hz.
CYCLE = "time_s,speed_kmh\n" + "".join(
    f"{t},{np.interp(t, [0, 2, 12, 20, 27, 30], [0, 0, 30, 30, 0, 0]):.2f}\n" for t in range(31))


def scenario(name: str, expect: str = "", bus: str = "ideal", payload: float = 2800, soc: float = 50) -> str:
    return (f'name = "{name}"\n[cycle]\npath = "cycle.csv"\n[vehicle]\npayload_kg = {payload}\n'
            f'[battery]\nsoc_initial_pct = {soc}\n[run]\nbus = "{bus}"\n' + (f"[expect]\n{expect}\n" if expect else ""))


@pytest.fixture
def suite(tmp_path: Path) -> Path:
    d = tmp_path / "suite"
    d.mkdir()
    (d / "cycle.csv").write_text(CYCLE)
    return d


def junit_cases(path: Path) -> dict[tuple[str, str], str]:
    """(scenario, criterion) -> pass | failure | skipped | error."""
    out = {}
    for case in ET.parse(path).getroot().iter("testcase"):
        status = next((c.tag for c in case if c.tag in ("failure", "skipped", "error")), "pass")
        out[(case.get("classname").split(".")[-1], case.get("name"))] = status
    return out


# The [expect] table.


@pytest.mark.parametrize("table, message", [
    ({"soc_final_pct": 40}, "band [low, high]"),
    ({"soc_final_pct": [45, 40]}, "low above high"),
    ({"energy_modes": ["EV", "XX"]}, "list of energy modes"),
    ({"switches": ["EV-CD"]}, "not a switch"),
    ({"switches": ["EV->EV"]}, "not a switch"),
    ({"v_err_max_kmh_max": "3"}, "must be a number"),
    ({"v_err_max_kmh_max": True}, "must be a number"),
    ({"bit_exact_with": "can"}, "one of ideal, sim"),
    ({"tolerance": {"v_kmh": -1}}, "a tolerance is >= 0"),
    ({"tolerance": {"speed": 1}}, "field 'expect.tolerance.speed': unknown signal or figure"),
    ({"tolerance": {"time_s": 1e9}}, "at most 5 s"),
    ({"switches": []}, "non-empty list"),
    ({"energy_modes": ["CD", "CD"]}, "cannot follow itself"),
    ({"soc_min_pct": 310}, "0 to 100"),
    ({"soc_min_pct": 60, "soc_max_pct": 40}, "above expect.soc_max_pct"),
    ({"soc_final_pct": [-5, 40]}, "SoC band"),
    ({"v_err_max_kmh_max": -1}, ">= 0"),
    ({"fuel": [0, 1]}, "unknown field 'expect.fuel'"),
])
def test_a_bad_expect_table_is_refused_with_the_field_named(table, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        parse_expect("s.toml", table, ("ideal", "sim"))


def test_a_bad_expect_table_is_a_user_error_before_anything_runs(suite, tmp_path, capsys):
    (suite / "a.toml").write_text(scenario("a", "energy_modes = ['EV', 'HYBRID']"))
    assert main(["regress", str(suite), "--out", str(tmp_path / "out"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "a.toml: field 'expect.energy_modes'" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def summary(**kw) -> dict:
    s = {"scenario": "x", "complete": True, "safety_violations": 0, "error_frames": 0, "v_err_rms_kmh": 0.4, "v_err_max_kmh": 2.0,
         "soc_min_pct": 30.0, "soc_max_pct": 66.0, "soc_final_pct": 40.0, "fuel_L_per_100km": 5.0,
         "bus_load_avg_pct": 19.0, "bus_load_peak_pct": 20.0,
         "mode_switches": [{"t_s": 20.0, "from": "EV", "to": "CD"}, {"t_s": 200.0, "from": "CD", "to": "CS"}]}
    s.update(kw)
    return s


def statuses(e: Expect, s: dict, on_bus: bool = True, on_can: bool = True) -> dict[str, str]:
    return {v.name: v.status for v in judge(e, s, "EV", on_bus, on_can)}


def test_each_criterion_passes_inside_and_fails_outside_its_bound():
    e = parse_expect("s", {"v_err_rms_kmh_max": 0.5, "v_err_max_kmh_max": 2.0, "soc_min_pct": 30.0,
                           "soc_max_pct": 66.0, "soc_final_pct": [39, 41], "fuel_L_per_100km": [4, 6],
                           "energy_modes": ["EV", "CD", "CS"], "switches": ["EV->CD", "CD->CS"],
                           "bus_load_peak_pct_max": 20.0}, ("ideal", "sim"))
    for edges in ({}, {"soc_final_pct": 39.0, "fuel_L_per_100km": 4.0}, {"soc_final_pct": 41.0, "fuel_L_per_100km": 6.0}):
        good = statuses(e, summary(v_err_rms_kmh=0.5, **edges))
        assert set(good.values()) == {"pass"}, good  # every bound is met exactly at its edge
    for field, value in [("v_err_rms_kmh", 0.51), ("v_err_max_kmh", 2.01), ("soc_min_pct", 29.99),
                         ("soc_max_pct", 66.01), ("soc_final_pct", 41.01), ("soc_final_pct", 38.99),
                         ("fuel_L_per_100km", 3.9), ("fuel_L_per_100km", 6.1),
                         ("bus_load_peak_pct", 20.1), ("safety_violations", 1), ("error_frames", 1)]:
        bad = statuses(e, summary(**{field: value}))
        failed = [k for k, v in bad.items() if v == "fail"]
        assert failed == [field], (field, failed)
    assert statuses(e, summary(complete=False))["complete"] == "fail"
    assert statuses(e, summary(error_frames=5), on_can=False)["error_frames"] == "skip", "sim: no error model"


def test_mode_criteria_need_the_order_and_the_required_switches():
    e = parse_expect("s", {"energy_modes": ["EV", "CD"], "switches": ["CD->CS"]}, ("ideal", "sim"))
    s = statuses(e, summary())
    assert s["energy_modes"] == "fail" and s["switches"] == "pass"  # EV, CD, CS visited
    back = summary(mode_switches=[{"t_s": 1.0, "from": "EV", "to": "CD"}])
    s = statuses(e, back)
    assert s["energy_modes"] == "pass" and s["switches"] == "fail"
    order = parse_expect("s", {"switches": ["CD->CS", "EV->CD"]}, ("ideal", "sim"))
    assert statuses(order, summary())["switches"] == "fail", "the required switches come in their order"


def test_bus_criteria_are_skipped_on_the_ideal_bus():
    e = parse_expect("s", {"bus_load_avg_pct_max": 1.0}, ("ideal", "sim"))
    s = statuses(e, summary(bus_load_avg_pct=None, error_frames=0), on_bus=False)
    assert s["bus_load_avg_pct"] == "skip" and "error_frames" not in s


def test_fault_verdicts_become_one_criterion_per_check():
    v = {"fault": "loss BMS_Status", "checks": {"detected": {"pass": True, "latency_ms": 60},
                                                 "recovered": {"pass": False, "latency_ms": None}}}
    s = statuses(Expect(), summary(fault_verdicts=[v]))
    assert s["fault[loss BMS_Status].detected"] == "pass" and s["fault[loss BMS_Status].recovered"] == "fail"


# Baselines.


def traces(n: int = 300) -> dict[str, np.ndarray]:
    t = np.arange(n) * 0.1
    tr = {"t_s": t}
    for k, key in enumerate(SIGNAL_TOL):
        tr[key] = np.sin(t / (k + 1)) * 10 + k
    return tr


def test_a_baseline_is_small_and_compares_equal_to_its_own_run():
    s, tr = summary(), traces(20000)  # 2000 s at 10 Hz
    base = baseline.make(s, tr, "sim")
    assert len(base["trace"]["t_s"]) <= baseline.MAX_POINTS + 1
    verdicts, changed = baseline.compare(base, s, tr, Expect())
    assert all(v.status == "pass" for v in verdicts) and not changed


def test_a_change_beyond_a_signals_tolerance_fails_and_is_plotted():
    s, tr = summary(), traces()
    base = baseline.make(s, tr, "sim")
    moved = dict(tr, v_kmh=tr["v_kmh"] + np.where(tr["t_s"] > 20, 0.6, 0.0))  # tolerance 0.5 km/h
    verdicts, changed = baseline.compare(base, s, moved, Expect())
    failed = [v.name for v in verdicts if v.status == "fail"]
    assert failed == ["baseline.v_kmh"] and set(changed) == {"v_kmh"}
    within = dict(tr, v_kmh=tr["v_kmh"] + 0.4)
    assert all(v.status == "pass" for v in baseline.compare(base, s, within, Expect())[0])


def test_figures_and_switch_times_are_compared_with_their_tolerances():
    s, tr = summary(), traces()
    base = baseline.make(s, tr, "sim")
    late = summary(mode_switches=[{"t_s": 21.5, "from": "EV", "to": "CD"}, {"t_s": 200.0, "from": "CD", "to": "CS"}])
    assert {v.name: v.status for v in baseline.compare(base, late, tr, Expect())[0]}["baseline.mode_switches"] == "fail"
    fuel = summary(fuel_L_per_100km=5.3)  # tolerance 0.2
    assert {v.name: v.status for v in baseline.compare(base, fuel, tr, Expect())[0]}["baseline.fuel_L_per_100km"] == "fail"
    short = {k: v[:100] for k, v in tr.items()}
    res = {v.name: v.detail for v in baseline.compare(base, s, short, Expect())[0] if v.status == "fail"}
    assert "ends at 9.9 s, the baseline at 29.9 s" in res["baseline.duration"]
    longer = {k: np.concatenate([v, v[-1] + 0.1 + v - v[0]]) if k == "t_s" else np.tile(v, 2) for k, v in tr.items()}
    res = {v.name: v.detail for v in baseline.compare(base, s, longer, Expect())[0] if v.status == "fail"}
    assert "the baseline at 29.9 s" in res["baseline.duration"], "a run longer than its baseline fails too"


def test_an_unreadable_baseline_is_a_user_error(tmp_path):
    p = tmp_path / "x.sim.json"
    p.write_text("{not json")
    with pytest.raises(ScenarioError, match="--update-baseline"):
        baseline.read(p)


def test_first_difference_names_row_and_column(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("t_s,v\n0.00,1\n0.10,2\n")
    b.write_text("t_s,v\n0.00,1\n0.10,3\n")
    assert first_difference(a, a) is None
    assert first_difference(a, b) == "row 3 (t=0.10 s), column v: 2 vs 3"
    b.write_text("t_s,v\n0.00,1\n0.10,2\n0.20,2\n")
    assert first_difference(a, b) == "one trace is longer"


# A suite end to end (the ideal bus, in this process: --workers 1).


def run(suite: Path, out: Path, *extra: str) -> int:
    return main(["regress", str(suite), "--out", str(out), "--workers", "1", *extra])


def test_a_passing_suite_writes_junit_markdown_and_html(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a", "v_err_max_kmh_max = 5.0\nenergy_modes = ['CD']"))
    (suite / "b.toml").write_text(scenario("b", "fuel_L_per_100km = [0, 100]", payload=0))
    out = tmp_path / "out"
    assert run(suite, out) == 0
    cases = junit_cases(out / "junit.xml")
    assert cases[("a", "v_err_max_kmh")] == "pass" and cases[("a", "energy_modes")] == "pass"
    assert cases[("b", "fuel_L_per_100km")] == "pass" and cases[("a", "baseline")] == "skipped"
    root = ET.parse(out / "junit.xml").getroot()
    assert int(root.get("failures")) == 0 and int(root.get("tests")) == len(cases)
    assert "2 of 2 scenarios pass" in (out / "regress.md").read_text()
    html = (out / "regress.html").read_text()
    assert html.count("data:image/png;base64,") >= 4  # velocity and SoC of each, embedded
    assert (out / "a" / "trace.csv").is_file() and (out / "b" / "summary.json").is_file()


def test_a_broken_criterion_fails_the_suite(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a", "v_err_max_kmh_max = 0.0001"))
    out = tmp_path / "out"
    assert run(suite, out) == 1
    assert junit_cases(out / "junit.xml")[("a", "v_err_max_kmh")] == "failure"
    assert "FAIL" in (out / "regress.md").read_text()


def test_a_behaviour_change_fails_against_the_baseline(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a"))
    out = tmp_path / "out"
    assert run(suite, out, "--update-baseline") == 0
    stored = suite / "baselines" / "a.ideal.json"
    assert stored.is_file() and stored.stat().st_size < 20_000
    assert run(suite, out) == 0, "the same run matches its baseline"
    (suite / "a.toml").write_text(scenario("a", payload=8000))  # a much heavier bus: other torques
    assert run(suite, out) == 1
    cases = junit_cases(out / "junit.xml")
    assert cases[("a", "baseline.tm_trq_Nm")] == "failure"
    assert cases[("a", "baseline.inputs")] == "failure", "the scenario itself was edited"
    assert "(payload_kg: 2800.0 -> 8000.0)" in (out / "regress.md").read_text(), "the field the user edited"
    assert (out / "a" / "baseline_diff.png").is_file()
    assert "Change against the baseline" in (out / "regress.md").read_text()


def test_a_cycle_edited_in_place_is_named_and_an_old_baseline_has_no_inputs_check(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a"))
    out = tmp_path / "out"
    assert run(suite, out, "--update-baseline") == 0
    stored = suite / "baselines" / "a.ideal.json"
    (suite / "cycle.csv").write_text(CYCLE.replace("\n12,30.00\n", "\n12,29.00\n"))  # one sample, 1 km/h
    assert (suite / "cycle.csv").read_text() != CYCLE
    run(suite, out)
    assert junit_cases(out / "junit.xml")[("a", "baseline.inputs")] == "failure"
    assert "cycle_sha256" in (out / "regress.md").read_text()
    base = json.loads(stored.read_text())
    del base["inputs"]  # a baseline recorded before inputs were kept
    stored.write_text(json.dumps(base))
    run(suite, out)
    assert ("a", "baseline.inputs") not in junit_cases(out / "junit.xml")


def test_bit_exactness_against_another_bus_is_judged(suite, tmp_path):
    """The ideal bus is not the frame-level one (sampling, quantisation, a step of
    delay): a criterion that asks for equality with sim must fail there, and one that
    names the run's own bus is skipped."""
    (suite / "a.toml").write_text(scenario("a", "bit_exact_with = 'sim'"))
    (suite / "b.toml").write_text(scenario("b", "bit_exact_with = 'sim'", bus="sim"))
    out = tmp_path / "out"
    assert run(suite, out) == 1
    cases = junit_cases(out / "junit.xml")
    assert cases[("a", "bit_exact_with_sim")] == "failure"
    assert cases[("b", "bit_exact_with_sim")] == "skipped"


def test_no_file_of_an_earlier_run_survives_in_the_output(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a"))
    out = tmp_path / "out"
    (out / "a").mkdir(parents=True)
    (out / "a" / "bus_stats.json").write_text("{}")  # as if an earlier sim run had left it
    assert run(suite, out) == 0
    assert not (out / "a" / "bus_stats.json").exists()


def test_user_errors_are_one_line(tmp_path, capsys):
    assert main(["regress", str(tmp_path / "nosuch")]) == 2
    assert "no such suite" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["regress", str(empty)]) == 2
    assert "no scenario files" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse: usage and the reason, exit 2
        main(["regress", str(empty), "--workers", "0"])
    assert exc.value.code == 2 and "at least 1" in capsys.readouterr().err


def test_the_shipped_suites_load_and_carry_criteria():
    """Every scenario of scenarios/regression has criteria beyond the defaults."""
    from pyhil.regress.suite import discover
    from pyhil.rig.scenario import load_scenario

    root = Path(__file__).resolve().parent.parent / "scenarios" / "regression"
    paths = discover(root)
    assert len(paths) >= 8
    for p in paths:
        e = load_scenario(p).expect
        assert e is not None and (e.maxima or e.bands or e.energy_modes or e.switches), p


def test_an_edge_moved_by_a_step_is_no_change_but_one_moved_by_a_second_is():
    """The comparison is a tube in time as well (`time_s`, 0.2 s): an engine start one
    10 ms step later does not fail the 60 rpm tolerance, one a second later does."""
    t = np.arange(0, 30, 0.01)
    tr = {"t_s": t, **{k: np.zeros_like(t) for k in SIGNAL_TOL}}
    tr["eng_spd_rpm"] = np.where(t >= 10.0, 1200.0, 0.0)
    base = baseline.make(summary(), tr, "sim")

    def moved(dt: float) -> str:
        now = dict(tr, eng_spd_rpm=np.where(t >= 10.0 + dt, 1200.0, 0.0))
        return {v.name: v.status for v in baseline.compare(base, summary(), now, Expect())[0]}["baseline.eng_spd_rpm"]

    assert moved(0.01) == "pass" and moved(-0.01) == "pass" and moved(0.15) == "pass"
    assert moved(1.0) == "fail"


# What the outside review of the regression found (each failed before its fix).


def flat(seconds: float = 60.0) -> dict[str, np.ndarray]:
    t = np.arange(0, seconds, 0.1)
    return {"t_s": t, **{k: np.zeros_like(t) for k in SIGNAL_TOL}}


def baseline_status(base: dict, now: dict[str, np.ndarray], key: str) -> str:
    return {v.name: v.status for v in baseline.compare(base, summary(), now, Expect())[0]}[f"baseline.{key}"]


def test_a_burst_between_two_baseline_points_is_a_change():
    """1.5 s of +500 Nm in a run whose baseline is flat: the envelope per interval keeps
    no sample-and-hope gap (it passed with one sample per 2.2 s)."""
    tr = flat(1320.0)
    base = baseline.make(summary(), tr, "sim")
    t = tr["t_s"]
    burst = dict(tr, tm_trq_Nm=np.where((t > 100.3) & (t < 101.8), 500.0, 0.0))
    assert baseline_status(base, burst, "tm_trq_Nm") == "fail"


def test_a_feature_of_the_baseline_missing_from_the_run_is_a_change():
    """Both ways: the baseline's 0.3 s engine speed peak must be there in the run."""
    tr = flat()
    t = tr["t_s"]
    base = baseline.make(summary(), dict(tr, eng_spd_rpm=np.where((t > 20) & (t < 20.3), 1500.0, 0.0)), "sim")
    assert baseline_status(base, tr, "eng_spd_rpm") == "fail"
    moved = dict(tr, eng_spd_rpm=np.where((t > 20.1) & (t < 20.4), 1500.0, 0.0))
    assert baseline_status(base, moved, "eng_spd_rpm") == "pass", "0.1 s later is within the time tube"


@pytest.mark.parametrize("damage", ["no-signal", "short", "no-figures", "bad-switch", "text-value", "figure-text",
                                    "times-back"])
def test_a_damaged_baseline_is_a_user_error_naming_the_fix(tmp_path, damage):
    base = baseline.make(summary(), traces(), "sim")
    if damage == "no-signal":
        del base["trace"]["batt_power_kW"]
    elif damage == "short":
        base["trace"]["v_kmh"]["max"] = base["trace"]["v_kmh"]["max"][:-3]
    elif damage == "no-figures":
        del base["figures"]
    elif damage == "bad-switch":
        base["mode_switches"] = [[1.0, "EV"]]
    elif damage == "text-value":
        base["trace"]["v_kmh"]["min"][3] = "12"
    elif damage == "figure-text":
        base["figures"]["fuel_L_per_100km"] = "5.0"
    else:
        base["trace"]["t_s"][4] = base["trace"]["t_s"][2]
    p = tmp_path / "x.sim.json"
    baseline.write(p, base)
    with pytest.raises(ScenarioError, match=r"x\.sim\.json: .*rewrite it with --update-baseline"):
        baseline.read(p)


def test_a_missing_or_foreign_baseline_fails_and_a_failing_run_records_none(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a"))
    out = tmp_path / "out"
    assert run(suite, out, "--update-baseline") == 0
    (suite / "b.toml").write_text(scenario("b", payload=0))  # a new scenario without its baseline
    assert run(suite, out) == 1
    assert junit_cases(out / "junit.xml")[("b", "baseline")] == "failure"
    (suite / "baselines" / "b.ideal.json").write_text((suite / "baselines" / "a.ideal.json").read_text())
    assert run(suite, out) == 1, "a's baseline copied for b"
    assert junit_cases(out / "junit.xml")[("b", "baseline")] == "failure"
    (suite / "c.toml").write_text(scenario("c", "v_err_max_kmh_max = 0.0001"))
    assert run(suite / "c.toml", tmp_path / "oc", "--update-baseline") == 1
    assert not (suite / "baselines" / "c.ideal.json").exists(), "no baseline from a run failing its criteria"


def test_a_renamed_scenario_leaves_an_orphan_that_is_reported(suite, tmp_path, capsys):
    (suite / "a.toml").write_text(scenario("a"))
    out = tmp_path / "out"
    assert run(suite, out, "--update-baseline") == 0
    (suite / "a.toml").write_text(scenario("a_renamed"))
    capsys.readouterr()
    assert run(suite, out) == 1, "a_renamed has no baseline"
    err = capsys.readouterr().err  # pyhil's diagnostics go to stderr, not to the root logger
    assert "baseline without a scenario" in err and "a.ideal.json" in err


@pytest.mark.parametrize("name", ["../victim", "/", "..", "a b", ""])
def test_a_scenario_name_cannot_leave_the_output_folder(suite, tmp_path, name):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("x")
    (suite / "a.toml").write_text(scenario(name))
    assert run(suite, tmp_path / "out") == 2
    assert (victim / "keep.txt").is_file()


def test_two_scenarios_of_one_name_are_refused(suite, tmp_path, capsys):
    (suite / "a.toml").write_text(scenario("same"))
    (suite / "b.toml").write_text(scenario("same"))
    assert run(suite, tmp_path / "out") == 2
    assert "is also that of" in capsys.readouterr().err


def test_a_fault_scenario_on_the_ideal_bus_is_refused_before_anything_runs(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a"))
    faults = Path(__file__).resolve().parent.parent / "scenarios" / "faults" / "crc.toml"
    (suite / "z.toml").write_text(faults.read_text())
    assert main(["regress", str(suite), "--out", str(tmp_path / "out"), "--bus", "ideal", "--workers", "1"]) == 2
    assert not (tmp_path / "out" / "a").exists()


def test_one_failing_scenario_is_its_error_the_others_are_judged_and_no_stale_report_stays(
        suite, tmp_path, monkeypatch):
    from pyhil.regress import suite as suite_mod

    (suite / "a.toml").write_text(scenario("a"))
    (suite / "b.toml").write_text(scenario("b"))
    out = tmp_path / "out"
    assert run(suite, out) == 0
    real = suite_mod.run_job

    def broken(job):
        if job.out_dir.name == "b":
            raise RuntimeError("a bug \x1b[31min\x1b[0m the rig")  # with colour codes, as a controller's stderr
        return real(job)

    monkeypatch.setattr(suite_mod, "run_job", broken)
    assert run(suite, out) == 1
    root = ET.parse(out / "junit.xml").getroot()  # parses: the control characters are escaped
    assert int(root.get("errors")) == 1 and int(root.get("failures")) == 0
    cases = junit_cases(out / "junit.xml")
    assert cases[("b", "run")] == "error" and cases[("a", "complete")] == "pass"
    ts = root.find("testsuite")
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d", ts.get("timestamp")) and ts.get("hostname")


def test_ctrl_c_stops_the_suite_and_the_rest_are_errors(suite, tmp_path, monkeypatch, capsys):
    from pyhil.regress import suite as suite_mod

    for n in "abc":
        (suite / f"{n}.toml").write_text(scenario(n))
    real = suite_mod.run_job

    def interrupted(job):
        r = real(job)
        if job.out_dir.name == "a":
            r["summary"]["complete"] = False  # Loop.run's answer to Ctrl-C
        return r

    monkeypatch.setattr(suite_mod, "run_job", interrupted)
    out = tmp_path / "out"
    assert run(suite, out) == 130
    cases = junit_cases(out / "junit.xml")
    assert cases[("b", "run")] == "error" and cases[("c", "run")] == "error"
    assert not (out / "b").exists(), "b never ran"


def test_jobs_that_raise_or_kill_their_worker_are_their_own_errors():
    """On a Dask LocalCluster: a job that raises, and one whose worker process dies (a
    crash in the controller library), each give their error result once; the others
    theirs (it used to end the batch with a traceback after 4 tries of the crash)."""
    import os

    from pyhil.parallel import run_jobs

    got = run_jobs(int, ["1", "x", "3"], workers=2, on_error=lambda job, exc: ("error", job, type(exc).__name__))
    assert sorted(map(str, got)) == sorted(["1", "3", "('error', 'x', 'ValueError')"])
    got = run_jobs(os._exit, [7, 8], workers=2, on_error=lambda job, exc: ("crash", job, type(exc).__name__))
    assert sorted(got) == [("crash", 7, "KilledWorker"), ("crash", 8, "KilledWorker")]


def test_relative_paths_work_as_typed(suite, tmp_path, monkeypatch):
    """The default --out is relative (results/regress/SUITE); the jobs carry absolute
    paths (a worker elsewhere has another working directory)."""
    from pyhil import resources

    (suite / "a.toml").write_text(scenario("a"))
    monkeypatch.setenv(resources.LIB_ENV, str(resources.library_path().resolve()))  # outside the checkout
    monkeypatch.chdir(tmp_path)
    assert main(["regress", "suite", "--out", "rel_out", "--workers", "1"]) == 0
    assert (tmp_path / "rel_out" / "a" / "trace.csv").is_file() and (tmp_path / "rel_out" / "junit.xml").is_file()


@pytest.mark.parametrize("suite_name", ["regression", "hil"])
def test_every_shipped_scenario_has_its_own_baseline(suite_name):
    from pyhil.regress.suite import discover
    from pyhil.rig.scenario import load_scenario

    root = Path(__file__).resolve().parent.parent / "scenarios" / suite_name
    for p in discover(root):
        sc = load_scenario(p)
        base = baseline.read(baseline.baseline_path(root, sc.name, sc.bus))
        assert (base["scenario"], base["bus"]) == (sc.name, baseline.bus_class(sc.bus)), p


def test_a_damaged_baseline_fails_its_scenario_and_the_reports_still_come(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a"))
    (suite / "b.toml").write_text(scenario("b", payload=0))
    out = tmp_path / "out"
    assert run(suite, out, "--update-baseline") == 0
    path = suite / "baselines" / "a.ideal.json"
    path.write_text(path.read_text()[:500])  # truncated
    assert run(suite, out) == 1
    cases = junit_cases(out / "junit.xml")
    assert cases[("a", "baseline")] == "failure" and cases[("b", "baseline.v_kmh")] == "pass"
    assert (out / "regress.html").is_file()


def test_a_scenario_named_like_a_report_is_refused(suite, tmp_path, capsys):
    (suite / "a.toml").write_text(scenario("junit.xml"))
    assert run(suite, tmp_path / "out") == 2
    assert "a report's file name" in capsys.readouterr().err


def test_the_missing_baseline_hint_keeps_the_bus(suite, tmp_path):
    (suite / "a.toml").write_text(scenario("a", bus="sim"))
    (suite / "baselines").mkdir()
    out = tmp_path / "out"
    assert main(["regress", str(suite), "--out", str(out), "--workers", "1", "--bus", "ideal"]) == 1
    root = ET.parse(out / "junit.xml").getroot()
    msg = next(c.find("failure").get("message") for c in root.iter("testcase") if c.get("name") == "baseline")
    assert "--bus ideal --update-baseline" in msg


def test_an_output_folder_holding_a_users_files_is_not_emptied(suite, tmp_path, capsys):
    """`--out .` in a checkout with a scenario named docs deleted the docs."""
    (suite / "docs.toml").write_text(scenario("docs"))
    out = tmp_path / "out"
    (out / "docs").mkdir(parents=True)
    (out / "docs" / "thesis.tex").write_text("two years of work")
    assert run(suite, out) == 2
    assert (out / "docs" / "thesis.tex").read_text() == "two years of work"
    assert "thesis.tex" in capsys.readouterr().err
    (out / "docs" / "thesis.tex").unlink()
    assert run(suite, out) == 0, "an empty folder, or one of an earlier run, is taken"
    assert run(suite, out) == 0
