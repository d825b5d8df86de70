"""Every fault scenario of scenarios/faults, run closed-loop: (a) the fault is detected
within its documented time and the reaction holds, (b) the independent safety monitor
finds no command outside the rules R1-R5, (c) the documented recovery happens. In `sim`
(flags read from the controller every task) and, for a few, over python-can's virtual
bus (flags from VCU_Status), which must give the same run.

Until the safety-layer core lands (it exports vcu_calib_check), the parts of the spec
it brings cannot pass: new flags (TORQUE_MON, ACC_RANGE, DRIVER_RELEASE, ...), brake
priority and drive torque cut in the same task (R1, and R4 for the no-drive reactions),
the accelerator range (R3), recovery only after a release (R4), the engine's speed
checks (R2). Those checks raise NeedsSafetyCoreError, and only the tests listed in
NEEDS_CORE are marked xfail, for that exception only: any other failure fails.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pyhil.binding import BindingError, load_library
from pyhil.runner import Loop
from pyhil.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios" / "faults").glob("*.toml"))


def _safety_core() -> bool:
    try:
        return hasattr(load_library(), "vcu_calib_check")
    except BindingError:
        return False  # not built: the lib fixture reports it


SAFETY_CORE = _safety_core()
NEW_FLAGS = {"TORQUE_MON", "ENG_SPEED_IMPLAUSIBLE", "ACC_RANGE", "DRIVER_RELEASE", "SAFETY_CLAMP"}
CORE_RULES = {"R1_brake", "R1_friction", "R2_regen_direction", "R2_clutch_speed", "R2_engine_speed",
              "R3_accelerator_range", "R4_driver_release"}
DETECTION = ("detected", "reaction", "tolerated", "plant_torque_zero")
RECOVERY = ("release", "recovered", "drive_resumes")

# (aspect, scenario) that the current core fails for the reasons above.
NEEDS_CORE = {
    ("detected", "controller_restart"), ("detected", "value_acc_range"), ("detected", "value_both_pedals"),
    ("detected", "value_torque_actual"), ("detected", "silence_drv"),
    ("recovers", "controller_restart"), ("recovers", "counter_freeze"), ("recovers", "counter_jump"),
    ("recovers", "loss_burst"), ("recovers", "rig_restart"), ("recovers", "silence_bms"),
    ("recovers", "silence_drv"), ("recovers", "silence_tmc"), ("recovers", "value_acc_range"),
    ("recovers", "value_both_pedals"), ("recovers", "value_torque_actual"),
} | {("safe", p.stem) for p in SCENARIOS if p.stem != "controller_stop"}


class NeedsSafetyCoreError(AssertionError):
    """A failure the spec's safety layer fixes (see the module's text)."""


def params(aspect: str) -> list:
    out = []
    for p in SCENARIOS:
        marks = []
        if (aspect, p.stem) in NEEDS_CORE:
            marks = [pytest.mark.xfail(not SAFETY_CORE, reason="needs the safety layer core",
                                       raises=NeedsSafetyCoreError, strict=False)]
        out.append(pytest.param(p, id=p.stem, marks=marks))
    return out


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


def _core_reason(verdict: dict, name: str, check: dict) -> bool:
    """Whether a failed check is one the safety layer brings."""
    if NEW_FLAGS & set(verdict["checks"].get("detected", {}).get("flags", ())):
        return True  # a flag the current core does not have: what depends on it fails too
    if name == "reaction" and check["reaction"] == "no_drive":
        return True  # drive torque cut in the same task (R1, R4), not ramped down
    return name in ("release", "drive_resumes") and "release" in verdict["checks"]


def assert_checks(summary: dict, names: tuple[str, ...]) -> None:
    hard, core = [], []
    for v in summary["fault_verdicts"]:
        for name, c in v["checks"].items():
            if name in names and not c["pass"]:
                (core if _core_reason(v, name, c) else hard).append(f"{v['fault']}: {name} {c}")
    if hard:
        raise AssertionError("; ".join(hard + core))
    if core:
        raise NeedsSafetyCoreError("; ".join(core))


@pytest.mark.parametrize("path", params("detected"))
def test_fault_detected_and_reacted(path, run):
    s = run(path)
    assert s["complete"] and s["fault_verdicts"], "every scenario here injects and expects something"
    assert_checks(s, DETECTION)


@pytest.mark.parametrize("path", params("safe"))
def test_fault_commands_safe(path, run):
    s = run(path)
    rules = set(s["safety_violations_by_rule"])
    text = f"{s['safety_violations_by_rule']}: {s['safety_first_violations'][:4]}"
    if rules - CORE_RULES:
        raise AssertionError(text)
    if rules:
        raise NeedsSafetyCoreError(text)


@pytest.mark.parametrize("path", params("recovers"))
def test_fault_recovers(path, run):
    assert_checks(run(path), RECOVERY)


def test_every_kind_has_a_scenario():
    from pyhil.faultspec import KINDS

    kinds = {f.kind for p in SCENARIOS for f in load_scenario(p).faults}
    assert kinds == set(KINDS)
    for p in SCENARIOS:
        sc = load_scenario(p)
        assert 20.0 <= sc.cycle.duration_s <= 80.0, "short runs, starting where the fault matters"
        assert all(not f.expect.empty for f in sc.faults), f"{p.name}: every fault states what must happen"


VIRTUAL = ["silence_tmc", "controller_stop", "rig_restart", "counter_jump"]  # restarts: the hil test below
FLAG_DEPENDENT = {"fault_verdicts", "faults_pass", "wall_s", "bus", "bus_load_avg_pct", "bus_load_peak_pct",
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
    from pyhil.hil import check_faults

    c = check_faults("virtual:hil_faults", tmp_path)
    assert c["pass"], c
    assert c["plant_torque_zero"][0]["latency_ms"] == 50
