"""`pyhil regress`: criteria, baselines, JUnit XML and reports, on tiny suites written
here (a 30 s cycle), so that every verdict is known beforehand."""

from __future__ import annotations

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
    ({"tolerance": {"speed": 1}}, "unknown signal or figure 'speed'"),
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


def statuses(e: Expect, s: dict, on_bus: bool = True) -> dict[str, str]:
    return {v.name: v.status for v in judge(e, s, "EV", on_bus)}


def test_each_criterion_passes_inside_and_fails_outside_its_bound():
    e = parse_expect("s", {"v_err_rms_kmh_max": 0.5, "v_err_max_kmh_max": 2.0, "soc_min_pct": 30.0,
                           "soc_max_pct": 66.0, "soc_final_pct": [39, 41], "fuel_L_per_100km": [4, 6],
                           "energy_modes": ["EV", "CD", "CS"], "switches": ["EV->CD", "CD->CS"],
                           "bus_load_peak_pct_max": 20.0}, ("ideal", "sim"))
    good = statuses(e, summary())
    assert set(good.values()) == {"pass"}, good  # every bound is met exactly at its edge
    for field, value in [("v_err_rms_kmh", 0.51), ("v_err_max_kmh", 2.01), ("soc_min_pct", 29.99),
                         ("soc_max_pct", 66.01), ("soc_final_pct", 41.01), ("fuel_L_per_100km", 3.9),
                         ("bus_load_peak_pct", 20.1), ("safety_violations", 1), ("error_frames", 1)]:
        bad = statuses(e, summary(**{field: value}))
        failed = [k for k, v in bad.items() if v == "fail"]
        assert failed == [field], (field, failed)
    assert statuses(e, summary(complete=False))["complete"] == "fail"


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
    assert "baseline.v_kmh" in res and "shorter" in res["baseline.v_kmh"]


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
    assert (out / "a" / "baseline_diff.png").is_file()
    assert "Change against the baseline" in (out / "regress.md").read_text()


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
