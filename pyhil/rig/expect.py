"""A scenario's pass criteria (its `[expect]` table) and their verdicts on a run.

    [expect]
    v_err_rms_kmh_max = 1.0          # velocity tracking: rms and worst error [km/h]
    v_err_max_kmh_max = 6.0
    soc_min_pct = 25                 # SoC never below / above over the run [%]
    soc_max_pct = 90
    soc_final_pct = [40, 45]         # final SoC band [%]
    energy_modes = ["EV", "CD"]      # the energy modes in the order visited (exactly)
    switches = ["EV->CD"]            # switches that must happen (in this order, others allowed)
    fuel_L_per_100km = [10, 30]      # bands, from summary.json
    elec_kWh_per_100km = [40, 120]
    safety_violations_max = 0        # the independent safety monitor (default 0: always checked)
    bus_load_avg_pct_max = 25        # bus runs only (skipped on the ideal bus)
    bus_load_peak_pct_max = 30
    error_frames_max = 0             # bus runs only (default 0)
    bit_exact_with = "sim"           # the trace equals a run of the same scenario on that bus
    [expect.tolerance]               # baseline comparison: allowed change per signal or figure
    v_kmh = 0.5
    fuel_L_per_100km = 0.3
    time_s = 0.2                     # an edge may move this much earlier or later (at most 5 s)

Always checked, whatever the table says: the run completed, the safety monitor found
nothing (unless `safety_violations_max` says otherwise), and every `[[fault]]` whose
`[fault.expect]` names checks passed them, one verdict per check.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pyhil.rig.scenario import ScenarioError

ENERGY_MODES = ("EV", "CD", "CS")
BUS_ONLY = ("bus_load_avg_pct_max", "bus_load_peak_pct_max", "error_frames_max")
MAX_KEYS = ("v_err_rms_kmh_max", "v_err_max_kmh_max", "safety_violations_max", *BUS_ONLY)
BAND_KEYS = ("soc_final_pct", "fuel_L_per_100km", "elec_kWh_per_100km", "fuel_L", "elec_kWh",
             "elec_kWh_from_soc_per_100km", "distance_km", "engine_on_s")
# Default baseline tolerances: trace signals (absolute, in their units) and summary figures.
SIGNAL_TOL = {"v_kmh": 0.5, "soc_pct": 0.05, "tm_trq_Nm": 60.0, "isg_trq_Nm": 60.0, "eng_trq_Nm": 60.0,
              "eng_spd_rpm": 60.0, "brake_friction_Nm": 600.0, "batt_power_kW": 6.0}
FIGURE_TOL = {"fuel_L_per_100km": 0.2, "elec_kWh_per_100km": 0.5, "soc_final_pct": 0.1,
              "v_err_rms_kmh": 0.05, "distance_km": 0.01, "engine_on_s": 2.0}
SWITCH_TIME_TOL_S = 1.0
TIME_TOL_S = 0.2  # the envelope holds within +- this of each interval (edges may move a step)
TIME_TOL_MAX_S = 5.0  # more would turn the signal comparison off


@dataclass(frozen=True)
class Expect:
    """The parsed `[expect]` table."""

    maxima: dict[str, float] = field(default_factory=dict)
    bands: dict[str, tuple[float, float]] = field(default_factory=dict)
    soc_min_pct: float | None = None
    soc_max_pct: float | None = None
    energy_modes: tuple[str, ...] | None = None
    switches: tuple[tuple[str, str], ...] = ()
    bit_exact_with: str | None = None
    signal_tol: dict[str, float] = field(default_factory=lambda: dict(SIGNAL_TOL))
    figure_tol: dict[str, float] = field(default_factory=lambda: dict(FIGURE_TOL))
    switch_time_tol_s: float = SWITCH_TIME_TOL_S
    time_tol_s: float = TIME_TOL_S


@dataclass(frozen=True)
class Verdict:
    """One criterion of one scenario: a JUnit test case."""

    name: str
    status: str  # pass | fail | skip
    detail: str

    @property
    def ok(self) -> bool:
        return self.status != "fail"


def _number(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{where} must be a number (got {v!r})")
    return float(v)


def _band(where: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise ScenarioError(f"{where} must be a band [low, high] (got {v!r})")
    lo, hi = _number(where, v[0]), _number(where, v[1])
    if lo > hi:
        raise ScenarioError(f"{where} = [{lo:g}, {hi:g}]: low above high")
    return lo, hi


def _modes(where: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not v or any(m not in ENERGY_MODES for m in v):
        raise ScenarioError(f"{where} must be a list of energy modes from {', '.join(ENERGY_MODES)} (got {v!r})")
    if any(a == b for a, b in itertools.pairwise(v)):  # a visit follows a switch: never twice in a row
        raise ScenarioError(f"{where} = {v!r}: a mode cannot follow itself (each entry is a visit after a switch)")
    return tuple(v)


def _switches(where: str, v: Any) -> tuple[tuple[str, str], ...]:
    out = []
    if not isinstance(v, list) or not v:
        raise ScenarioError(f"{where} must be a non-empty list such as [\"EV->CD\"] (got {v!r})")
    for s in v:
        parts = s.split("->") if isinstance(s, str) else []
        if len(parts) != 2 or any(p.strip() not in ENERGY_MODES for p in parts) or parts[0].strip() == parts[1].strip():
            raise ScenarioError(f"{where}: {s!r} is not a switch such as \"EV->CD\" between {', '.join(ENERGY_MODES)}")
        out.append((parts[0].strip(), parts[1].strip()))
    return tuple(out)


def _tolerances(where: str, table: Any) -> tuple[dict[str, float], dict[str, float], float, float]:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where} must be a table of signal = tolerance")
    sig, fig, sw, tt = dict(SIGNAL_TOL), dict(FIGURE_TOL), SWITCH_TIME_TOL_S, TIME_TOL_S
    for key, v in table.items():
        at = f"{where[:-1]}.{key}'"  # field 'expect.tolerance.KEY'
        tol = _number(at, v)
        if tol < 0:
            raise ScenarioError(f"{at} = {tol:g}: a tolerance is >= 0")
        if key in ("time_s", "switch_time_s") and tol > TIME_TOL_MAX_S:
            raise ScenarioError(f"{at} = {tol:g}: at most {TIME_TOL_MAX_S:g} s (more turns the comparison off)")
        if key in SIGNAL_TOL:
            sig[key] = tol
        elif key in FIGURE_TOL:
            fig[key] = tol
        elif key == "switch_time_s":
            sw = tol
        elif key == "time_s":
            tt = tol
        else:
            known = ", ".join([*SIGNAL_TOL, *FIGURE_TOL, "switch_time_s", "time_s"])
            raise ScenarioError(f"{at}: unknown signal or figure (known: {known})")
    return sig, fig, sw, tt


def parse_expect(source: str, table: Mapping[str, Any] | None, buses: tuple[str, ...]) -> Expect:
    """`table`: the scenario's raw `[expect]` (None: the defaults). `source` names the
    file in messages; `buses`: the in-process bus names `bit_exact_with` may take."""
    if table is None:
        return Expect()
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: 'expect' must be a [section]")
    maxima: dict[str, float] = {}
    bands: dict[str, tuple[float, float]] = {}
    kw: dict[str, Any] = {}
    for key, v in table.items():
        where = f"{source}: field 'expect.{key}'"
        if key in MAX_KEYS:
            maxima[key] = _number(where, v)
            if maxima[key] < 0:
                raise ScenarioError(f"{where} = {v!r}: a maximum of a count, error or load is >= 0")
        elif key in BAND_KEYS:
            bands[key] = _band(where, v)
        elif key in ("soc_min_pct", "soc_max_pct"):
            kw[key] = _number(where, v)
            if not 0 <= kw[key] <= 100:
                raise ScenarioError(f"{where} = {v!r}: a SoC in % (0 to 100)")
        elif key == "energy_modes":
            kw[key] = _modes(where, v)
        elif key == "switches":
            kw[key] = _switches(where, v)
        elif key == "bit_exact_with":
            if v not in buses:
                raise ScenarioError(f"{where} = {v!r}: one of {', '.join(buses)}")
            kw[key] = v
        elif key == "tolerance":
            kw["signal_tol"], kw["figure_tol"], kw["switch_time_tol_s"], kw["time_tol_s"] = _tolerances(where, v)
        else:
            known = ", ".join([*MAX_KEYS, *BAND_KEYS, "soc_min_pct", "soc_max_pct", "energy_modes", "switches",
                               "bit_exact_with", "tolerance"])
            raise ScenarioError(f"{source}: unknown field 'expect.{key}' (known: {known})")
    if kw.get("soc_min_pct", 0) > kw.get("soc_max_pct", 100):
        raise ScenarioError(f"{source}: expect.soc_min_pct {kw['soc_min_pct']:g} is above expect.soc_max_pct "
                            f"{kw['soc_max_pct']:g}")
    if "soc_final_pct" in bands and not 0 <= bands["soc_final_pct"][0] <= bands["soc_final_pct"][1] <= 100:
        raise ScenarioError(f"{source}: field 'expect.soc_final_pct' = {list(bands['soc_final_pct'])}: "
                            "a SoC band in % (0 to 100)")
    return Expect(maxima=maxima, bands=bands, **kw)


def visited_modes(summary: Mapping[str, Any], first: str) -> tuple[str, ...]:
    """The energy modes in the order visited: the first, then each switch's target."""
    return (first, *(s["to"] for s in summary["mode_switches"]))


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:g}"


def judge(e: Expect, summary: Mapping[str, Any], first_mode: str, on_bus: bool,
          on_can: bool = False) -> list[Verdict]:
    """The verdicts of every criterion on one run's summary (bit-exactness and the
    baseline are judged by the suite, which has the other runs). `on_bus`: a frame-level
    run (sim or CAN); `on_can`: on a CAN interface, where error frames can occur."""
    out = [Verdict("complete", "pass" if summary.get("complete") else "fail",
                   "the run completed" if summary.get("complete") else "the run stopped early")]
    maxima = {"safety_violations_max": 0.0, **({"error_frames_max": 0.0} if on_bus else {}), **e.maxima}
    for key, limit in maxima.items():
        fig = key.removesuffix("_max")
        if key in BUS_ONLY and not on_bus:
            out.append(Verdict(fig, "skip", "not a bus run (ideal)"))
            continue
        if key == "error_frames_max" and not on_can:
            out.append(Verdict(fig, "skip", "the simulated bus has no error model"))
            continue
        v = summary.get(fig)
        ok = v is not None and v <= limit
        detail = f"{fig} = {_fmt(v)} (at most {limit:g})"
        if fig == "safety_violations" and v:
            detail += ": " + "; ".join(summary.get("safety_first_violations", [])[:3])
        out.append(Verdict(fig, "pass" if ok else "fail", detail))
    for key, (lo, hi) in e.bands.items():
        v = summary.get(key)
        ok = v is not None and lo <= v <= hi
        out.append(Verdict(key, "pass" if ok else "fail", f"{key} = {_fmt(v)} (band [{lo:g}, {hi:g}])"))
    if e.soc_min_pct is not None:
        v = summary["soc_min_pct"]
        out.append(Verdict("soc_min_pct", "pass" if v >= e.soc_min_pct else "fail",
                           f"lowest SoC {v:g} % (at least {e.soc_min_pct:g} %)"))
    if e.soc_max_pct is not None:
        v = summary["soc_max_pct"]
        out.append(Verdict("soc_max_pct", "pass" if v <= e.soc_max_pct else "fail",
                           f"highest SoC {v:g} % (at most {e.soc_max_pct:g} %)"))
    seen = visited_modes(summary, first_mode)
    if e.energy_modes is not None:
        ok = seen == e.energy_modes
        out.append(Verdict("energy_modes", "pass" if ok else "fail",
                           f"visited {' -> '.join(seen)} (expected {' -> '.join(e.energy_modes)})"))
    if e.switches:
        done = [(s["from"], s["to"]) for s in summary["mode_switches"]]
        k, missing = 0, None
        for want in e.switches:  # an ordered subsequence
            while k < len(done) and done[k] != want:
                k += 1
            if k == len(done):
                missing = want
                break
            k += 1
        out.append(Verdict("switches", "pass" if missing is None else "fail",
                           "required switches " + ", ".join(f"{a}->{b}" for a, b in e.switches)
                           + ("" if missing is None else f": {missing[0]}->{missing[1]} missing")
                           + f" (seen {', '.join(f'{a}->{b}' for a, b in done) or 'none'})"))
    for v in summary.get("fault_verdicts") or []:
        for check, c in v["checks"].items():
            detail = ", ".join(f"{k}={c[k]}" for k in c if k != "pass")
            out.append(Verdict(f"fault[{v['fault']}].{check}", "pass" if c["pass"] else "fail", detail))
    return out
