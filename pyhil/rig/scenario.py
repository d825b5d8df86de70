"""Scenario files (TOML): what to drive, with which bus, from which state.

    name = "paper_3x_ccbc_10Ah"
    description = "..."
    [cycle]
    name = "ccbc"            # a shipped cycle, or: path = "my_cycle.csv" (time_s,speed_kmh)
    repetitions = 3
    start_s = 1228           # optional: begin there (the bus starts at rest: pick a stop)
    duration_s = 100         # optional: only 100 s (from start_s)
    [vehicle]
    payload_kg = 2800        # on top of the 10,300 kg unladen bus (2800 = full load)
    grade_pct = 0.0
    [battery]
    soc_initial_pct = 85
    capacity_Ah = 10         # optional override of the 72 Ah pack's capacity (SoC only)
    [run]
    bus = "ideal"            # ideal | sim (the CLI's --bus wins)
    trace_hz = 10
    [driver]
    release_at_s = [14.0]    # optional: the driver lifts off the accelerator at these times ...
    release_for_s = 0.5      # ... for this long (braking still allowed)
    [[fault]]                # any number: faults the rig injects (pyhil/rig/faultspec.py, docs/faults.md)
    kind = "silence"
    target = "TMC"
    start_s = 20
    [expect]                 # optional: pass criteria for `pyhil regress` (pyhil/rig/expect.py)
    soc_final_pct = [40, 45]
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pyhil.can.dbc import DbcError, load_dbc
from pyhil.errors import UserError
from pyhil.plant.maps import DataFileError
from pyhil.rig.cycles import Cycle, load_cycle
from pyhil.rig.faultspec import FaultSpec, FaultSpecError, parse_faults

if TYPE_CHECKING:
    from pyhil.rig.expect import Expect

UNLADEN_KG = 10300.0
BUS_MODES = ("ideal", "sim")
START_MAX_KMH = 2.0  # a cycle window must begin (nearly) at rest: the plant starts there


class ScenarioError(UserError):
    """A scenario file is unusable; the message names the file and the field."""


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    cycle: Cycle
    payload_kg: float
    grade_pct: float
    soc_initial_pct: float
    capacity_Ah: float | None
    bus: str
    trace_hz: float
    source: Path | None = None
    faults: tuple[FaultSpec, ...] = ()
    driver_releases: tuple[tuple[float, float], ...] = ()  # (from, to) s: accelerator released
    expect: Expect | None = None  # the [expect] table, parsed (None: the defaults)

    def accelerator_released(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.driver_releases)

    @property
    def mass_kg(self) -> float:
        return UNLADEN_KG + self.payload_kg


SCHEMA: dict[str, dict[str, tuple[type | tuple[type, ...], bool]]] = {
    "cycle": {"name": (str, False), "path": (str, False), "repetitions": (int, False),
              "start_s": ((int, float), False), "duration_s": ((int, float), False)},
    "vehicle": {"payload_kg": ((int, float), False), "grade_pct": ((int, float), False)},
    "battery": {"soc_initial_pct": ((int, float), True), "capacity_Ah": ((int, float), False)},
    "run": {"bus": (str, False), "trace_hz": ((int, float), False)},
    "driver": {"release_at_s": (list, False), "release_for_s": ((int, float), False)},
}


NAME_RE = re.compile(r"[A-Za-z0-9_.-]{1,80}")


def _check_fields(path: Path, doc: dict[str, Any]) -> None:
    for key, value in doc.items():
        if key in ("name", "description"):
            if not isinstance(value, str):
                raise ScenarioError(f"{path}: field '{key}' must be a string")
            # The name names output folders and baselines: no path separators, no '..'
            if key == "name" and (not NAME_RE.fullmatch(value) or value in (".", "..")):
                raise ScenarioError(f"{path}: field 'name' = {value!r}: letters, digits, '_', '-' and '.' "
                                    "only (it names the output folder and the baseline)")
            continue
        if key in ("fault", "expect"):
            continue  # checked by pyhil.rig.faultspec once the cycle is known, and pyhil.rig.expect
        if key not in SCHEMA:
            raise ScenarioError(f"{path}: unknown section or field '{key}' (known: {', '.join(SCHEMA)}, fault, expect)")
        if not isinstance(value, dict):
            raise ScenarioError(f"{path}: '{key}' must be a [section]")
        for field, v in value.items():
            if field not in SCHEMA[key]:
                raise ScenarioError(f"{path}: unknown field '{key}.{field}' (known: {', '.join(SCHEMA[key])})")
            types, _ = SCHEMA[key][field]
            if isinstance(v, bool) or not isinstance(v, types):
                raise ScenarioError(f"{path}: field '{key}.{field}' has the wrong type ({type(v).__name__})")
        for field, (_, required) in SCHEMA[key].items():
            if required and field not in value:
                raise ScenarioError(f"{path}: missing field '{key}.{field}'")
    if "battery" not in doc:
        raise ScenarioError(f"{path}: missing section [battery] (soc_initial_pct)")


def _in_range(path: Path, field: str, v: float, lo: float, hi: float) -> float:
    if not lo <= v <= hi:
        raise ScenarioError(f"{path}: field '{field}' = {v:g} outside [{lo:g}, {hi:g}]")
    return float(v)


def load_scenario(path: Path | str) -> Scenario:
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{path}: a folder, not a scenario file (`pyhil regress` runs a folder of them)")
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file not found")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # a BOM is skipped
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    _check_fields(path, doc)
    cyc = doc.get("cycle", {})
    if ("name" in cyc) == ("path" in cyc):
        raise ScenarioError(f"{path}: give exactly one of 'cycle.name' and 'cycle.path'")
    reps = cyc.get("repetitions", 1)
    if not 1 <= reps <= 1000:
        raise ScenarioError(f"{path}: field 'cycle.repetitions' = {reps} outside [1, 1000]")
    try:
        cycle = load_cycle(cyc.get("name") or cyc["path"], base=path.parent).repeated(reps)
    except DataFileError as exc:
        raise ScenarioError(f"{path}: field 'cycle.{'name' if 'name' in cyc else 'path'}': {exc}") from None
    if "start_s" in cyc:
        cycle = _window_start(path, cycle, cyc["start_s"])
    else:
        _check_start(path, cycle, f"cycle {cycle.name!r}", "pick one with 'cycle.start_s' or add a standstill "
                     "row at its start")
    if "duration_s" in cyc:
        cycle = cycle.first(_in_range(path, "cycle.duration_s", cyc["duration_s"], 1.0, cycle.duration_s))
    veh, bat, run = doc.get("vehicle", {}), doc["battery"], doc.get("run", {})
    bus = run.get("bus", "ideal")
    if bus not in BUS_MODES:
        raise ScenarioError(f"{path}: field 'run.bus' = {bus!r}: one of {', '.join(BUS_MODES)}")
    cap = bat.get("capacity_Ah")
    releases = _releases(path, doc.get("driver", {}), cycle.duration_s)
    faults: tuple[FaultSpec, ...] = ()
    if "fault" in doc:
        try:
            faults = parse_faults(doc["fault"], load_dbc(), cycle.duration_s)
        except (FaultSpecError, DbcError) as exc:
            raise ScenarioError(f"{path}: {exc}") from None
    from pyhil.rig.expect import parse_expect  # here, not at the top: expect imports this module

    expect = parse_expect(str(path), doc.get("expect"), BUS_MODES)
    name = doc.get("name", path.stem)
    if not NAME_RE.fullmatch(name) or name in (".", ".."):  # a file name's stem
        raise ScenarioError(f"{path}: the file's name {name!r} is the scenario's name, which names output "
                            "folders and baselines: letters, digits, '_', '-' and '.' only; rename the file "
                            "or give a field name = \"...\"")
    return Scenario(
        name=name,
        description=doc.get("description", ""),
        cycle=cycle,
        payload_kg=_in_range(path, "vehicle.payload_kg", veh.get("payload_kg", 2800.0), 0.0, 8000.0),
        grade_pct=_in_range(path, "vehicle.grade_pct", veh.get("grade_pct", 0.0), -15.0, 15.0),
        soc_initial_pct=_in_range(path, "battery.soc_initial_pct", bat["soc_initial_pct"], 5.0, 100.0),
        capacity_Ah=None if cap is None else _in_range(path, "battery.capacity_Ah", cap, 1.0, 1000.0),
        bus=bus,
        trace_hz=_in_range(path, "run.trace_hz", run.get("trace_hz", 10.0), 0.1, 100.0),
        source=path,
        faults=faults,
        driver_releases=releases,
        expect=expect,
    )


def _releases(path: Path, drv: dict[str, Any], run_s: float) -> tuple[tuple[float, float], ...]:
    """Scripted lift-offs: a driver releases the accelerator when the bus stops pulling
    (a fault scenario's recovery may need it); the PI driver alone would not."""
    times = drv.get("release_at_s", [])
    span = _in_range(path, "driver.release_for_s", drv.get("release_for_s", 0.5), 0.05, 60.0)
    out = []
    for t in times:
        if isinstance(t, bool) or not isinstance(t, (int, float)):
            raise ScenarioError(f"{path}: field 'driver.release_at_s' holds {t!r}: times in s")
        out.append((_in_range(path, "driver.release_at_s", t, 0.0, run_s), float(t) + span))
    return tuple(out)


def _window_start(path: Path, cycle: Cycle, start: float) -> Cycle:
    """The cycle from `start` on; it must begin (nearly) at rest, as the bus does."""
    start = _in_range(path, "cycle.start_s", start, 0.0, float(cycle.time_s[-1]) - 1.0)
    window = cycle.starting_at(start)
    _check_start(path, window, f"field 'cycle.start_s' = {start:g}: the cycle there", "pick a stop")
    return window


def _check_start(path: Path, cycle: Cycle, what: str, fix: str) -> None:
    """The bus starts at rest (the rig's driver keeps the pedal released for the first
    KEY_ON_S, pyhil.rig.runner, and presses it only then)."""
    if cycle.speed_kmh[0] > START_MAX_KMH:
        raise ScenarioError(f"{path}: {what} begins at {cycle.speed_kmh[0]:.1f} km/h; the bus starts at rest, so a "
                            f"cycle must begin at a stop (<= {START_MAX_KMH:g} km/h): {fix}")
