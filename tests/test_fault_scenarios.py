"""Every fault scenario of scenarios/faults, run closed-loop: (a) the fault is detected
within its documented time and the reaction holds, (b) the independent safety monitor
finds no command outside the rules R1-R5, (c) the documented recovery happens. In `sim`
(flags read from the controller every task) and, for a few, over python-can's virtual
bus (flags from VCU_Status), which must give the same run.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios" / "faults").glob("*.toml"))
DETECTION = ("detected", "reaction", "tolerated", "plant_torque_zero")
RECOVERY = ("release", "recovered", "drive_resumes")


@pytest.fixture(scope="module")
def run(tmp_path_factory, lib):
    cache: dict[tuple[str, str], dict] = {}

    def get(path: Path, bus: str = "sim") -> dict:
        key = (path.stem, bus)
        if key not in cache:
            out = tmp_path_factory.mktemp(f"{path.stem}-{bus.replace(':', '_')}")
            cache[key] = Loop(load_scenario(path), bus, lib=lib).run(out).summary
        return cache[key]

    return get


def assert_checks(summary: dict, names: tuple[str, ...]) -> None:
    bad = [f"{v['fault']}: {name} {c}" for v in summary["fault_verdicts"] for name, c in v["checks"].items()
           if name in names and not c["pass"]]
    assert not bad, "; ".join(bad)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_fault_detected_and_reacted(path, run):
    s = run(path)
    assert s["complete"] and s["fault_verdicts"], "every scenario here injects and expects something"
    assert_checks(s, DETECTION)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_fault_commands_safe(path, run):
    s = run(path)
    assert s["safety_violations"] == 0, f"{s['safety_violations_by_rule']}: {s['safety_first_violations'][:4]}"


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_fault_recovers(path, run):
    assert_checks(run(path), RECOVERY)


def test_every_kind_has_a_scenario():
    from pyhil.rig.faultspec import KINDS

    kinds = {f.kind for p in SCENARIOS for f in load_scenario(p).faults}
    assert kinds == set(KINDS)
    for p in SCENARIOS:
        sc = load_scenario(p)
        assert 20.0 <= sc.cycle.duration_s <= 80.0, "short runs, starting where the fault matters"
        assert all(not f.expect.empty for f in sc.faults), f"{p.name}: every fault states what must happen"


VIRTUAL = ["silence_tmc", "controller_stop", "rig_restart", "counter_jump"]  # restarts: the hil test below
FLAG_DEPENDENT = {"fault_verdicts", "faults_pass", "wall_s", "bus", "files", "bus_load_avg_pct", "bus_load_peak_pct",
                  "controller_report", "error_frames"}


@pytest.mark.parametrize("name", VIRTUAL)
def test_fault_scenario_over_virtual_bus(name, run):
    """The same faults through python-can: the same run as in sim, flags from VCU_Status."""
    path = ROOT / "scenarios" / "faults" / f"{name}.toml"
    sim, can = run(path), run(path, f"virtual:f_{name}")
    diff = {k: (sim[k], can.get(k)) for k in sim if k not in FLAG_DEPENDENT and sim[k] != can.get(k)}
    assert diff == {}, "fault injection, nodes and monitor act the same on both transports"
    for vs, vc in zip(sim["fault_verdicts"], can["fault_verdicts"], strict=True):
        assert vc["flag_source"].startswith("VCU_Status")
        for check, c in vc["checks"].items():
            if check == "detected" and c["pass"]:
                assert c["latency_ms"] <= c["limit_ms"] + 90, "VCU_Status every 100 ms"
                assert c["latency_ms"] >= vs["checks"][check]["latency_ms"], "never earlier than in-process"
            if check in ("reaction", "plant_torque_zero", "tolerated", "release", "drive_resumes"):
                assert c == vs["checks"][check], f"{check}: from commands, not flags: identical"


def test_hil_fault_check_on_the_virtual_bus(tmp_path):
    """`make hil`'s fault check (the vcu process restarted), here with the virtual node."""
    from pyhil.tools.hil import check_faults

    c = check_faults("virtual:hil_faults", tmp_path)
    assert c["pass"], c
    assert c["plant_torque_zero"][0]["latency_ms"] == 50
