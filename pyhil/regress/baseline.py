"""Baselines: a compact record of a run (summary figures, energy-mode switches and a
decimated trace) kept in the repository, and the comparison of a later run with it.

A baseline is `SUITE/baselines/NAME.BUS.json` (BUS: `ideal`, or `sim` for every
frame-level run: `sim` and a CAN bus in lockstep give the same trace bit for bit).
`pyhil regress SUITE --update-baseline` writes them; a normal run compares with the
scenario's tolerances (`[expect.tolerance]`, defaults in pyhil.rig.expect) and
fails on a change larger than those, with a plot of the difference. It also records
the scenario's inputs (`inputs`: cycle, its fingerprint, mass, grade, SoC, faults): a
run of an edited scenario against an old baseline fails as such, not as a behaviour
change (baselines without them, from before, are compared as they are).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pyhil.rig.expect import FIGURE_TOL, SIGNAL_TOL, Expect, Verdict
from pyhil.rig.scenario import Scenario, ScenarioError

FORMAT = 2  # 2: a min/max envelope per interval (1: one sample per interval)
BASELINE_HZ = 1.0  # one interval per second ...
MAX_POINTS = 600  # ... and no more than this per signal (longer runs get longer intervals)


def bus_class(bus: str) -> str:
    return "ideal" if bus == "ideal" else "sim"


def baseline_path(suite: Path, name: str, bus: str) -> Path:
    return suite / "baselines" / f"{name}.{bus_class(bus)}.json"


def intervals(t: np.ndarray) -> np.ndarray:
    """The start times of the baseline's intervals over a trace's time axis."""
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    step_s = max(1.0 / BASELINE_HZ, span / MAX_POINTS)
    n = max(1, int(np.ceil(span / step_s - 1e-9)))
    return float(t[0]) + step_s * np.arange(n)


def envelope(trace: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Per interval [start_i, start_i+1) (the last one closed at the trace's end) the
    minimum and maximum of every compared signal: a burst between two intervals' starts
    is kept, unlike with one sample per interval."""
    t = trace["t_s"]
    starts = intervals(t)
    first = np.searchsorted(t, starts - 1e-6)  # every interval holds at least one sample
    out: dict[str, Any] = {"t_s": [round(float(x), 3) for x in starts], "t_end_s": round(float(t[-1]), 3)}
    for key in SIGNAL_TOL:
        v = np.asarray(trace[key], dtype=float)
        out[key] = {"min": [round(float(x), 4) for x in np.minimum.reduceat(v, first)],
                    "max": [round(float(x), 4) for x in np.maximum.reduceat(v, first)]}
    return out


def inputs(sc: Scenario) -> dict[str, Any]:
    """What the scenario feeds the run, as a baseline records it: readable fields, a
    fingerprint of the cycle's samples (a CSV edited in place) and the faults."""
    cyc = np.stack([np.round(sc.cycle.time_s, 6), np.round(sc.cycle.speed_kmh, 6)])
    return {
        "cycle": sc.cycle.name,
        "cycle_s": round(float(sc.cycle.duration_s), 3),
        "cycle_sha256": hashlib.sha256(np.ascontiguousarray(cyc, dtype="<f8").tobytes()).hexdigest()[:16],
        "payload_kg": sc.payload_kg,
        "grade_pct": sc.grade_pct,
        "soc_initial_pct": sc.soc_initial_pct,
        "capacity_Ah": sc.capacity_Ah,
        "driver_releases": [list(r) for r in sc.driver_releases],
        "faults": [_fault(f) for f in sc.faults],
    }


def _fault(f: Any) -> str:
    """A fault as the run injects it (not its pass criteria, which are not inputs);
    numbers as floats, so 40 and 40.0 read the same."""
    def num(v: Any) -> Any:
        return f"{float(v):g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else v

    params = ", ".join(f"{k}={num(v)}" for k, v in sorted(f.params.items()))
    ids = ",".join(f"0x{i:X}" for i in f.frame_ids)
    end = "end" if f.duration_s is None else f"{float(f.duration_s):g} s"
    return f"{f.kind} on {f.target} [{ids}] at {float(f.start_s):g} s for {end}" + (f" ({params})" if params else "")


def changed_inputs(base: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """The inputs that differ, as 'field: baseline -> now' (none for an old baseline)."""
    was = base.get("inputs")
    if was is None:
        return []
    return [f"{k}: {was.get(k)!r} -> {now.get(k)!r}" for k in sorted(set(was) | set(now)) if was.get(k) != now.get(k)]


def make(summary: Mapping[str, Any], trace: Mapping[str, np.ndarray], bus: str,
         scenario_inputs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "scenario": summary["scenario"],
        "bus": bus_class(bus),
        "inputs": dict(scenario_inputs) if scenario_inputs is not None else None,
        "figures": {k: summary.get(k) for k in FIGURE_TOL},
        "mode_switches": [[s["t_s"], s["from"], s["to"]] for s in summary["mode_switches"]],
        "trace": envelope(trace),
    }


def write(path: Path, base: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(base, separators=(",", ":")) + "\n")


def _valid(base: Any) -> str | None:
    """What is wrong with a parsed baseline, or None."""
    if not isinstance(base, dict) or base.get("format") != FORMAT:
        return f"not a baseline of this version (format {FORMAT})"
    for key, kind in (("scenario", str), ("bus", str), ("figures", dict), ("mode_switches", list),
                      ("trace", dict)):
        if not isinstance(base.get(key), kind):
            return f"'{key}' missing or of the wrong type"
    if base.get("inputs") is not None and not isinstance(base["inputs"], dict):
        return "'inputs' is not a table"
    if any(not (isinstance(s, list) and len(s) == 3 and _num(s[0]) and isinstance(s[1], str)
                and isinstance(s[2], str)) for s in base["mode_switches"]):
        return "'mode_switches' entries are not [t_s, from, to]"
    bad = [k for k in FIGURE_TOL if k not in base["figures"]] + \
        [k for k, v in base["figures"].items() if v is not None and not _num(v)]
    if bad:
        return f"'figures.{bad[0]}' missing or not a number"
    tr = base["trace"]
    if not (isinstance(tr.get("t_s"), list) and tr["t_s"] and all(map(_num, tr["t_s"])) and _num(tr.get("t_end_s"))):
        return "'trace.t_s' or 'trace.t_end_s' missing or not numbers"
    if any(b <= a for a, b in itertools.pairwise(tr["t_s"])) or tr["t_end_s"] < tr["t_s"][-1]:
        return "'trace.t_s' does not increase"
    n = len(tr["t_s"])
    for key in SIGNAL_TOL:
        sig = tr.get(key)
        if not (isinstance(sig, dict) and isinstance(sig.get("min"), list) and isinstance(sig.get("max"), list)
                and len(sig["min"]) == len(sig["max"]) == n and all(map(_num, sig["min"] + sig["max"]))):
            return f"'trace.{key}' missing or not {n} min/max pairs of numbers"
    return None


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def read(path: Path) -> dict[str, Any]:
    try:
        base = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: unreadable baseline ({exc}); rewrite it with --update-baseline") from None
    why = _valid(base)
    if why is not None:
        raise ScenarioError(f"{path}: {why}; rewrite it with --update-baseline")
    return base


Changed = dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]]


def _signal(starts: np.ndarray, t_end: float, lo: np.ndarray, hi: np.ndarray, t: np.ndarray, v: np.ndarray,
            tol: float, tube_s: float) -> tuple[float, float, str]:
    """The largest violation of the envelope, both ways: (amount, time, what). A run
    sample may lie within its interval's [min, max] +- tol, near an interval's edge
    (within tube_s) within the neighbour's too; and every interval's min and max must be
    reached by the run within tube_s of the interval, +- tol."""
    ends = np.append(starts[1:], t_end)
    idx = np.clip(np.searchsorted(starts, t + 1e-6, side="right") - 1, 0, starts.size - 1)
    lo_ok, hi_ok = lo[idx].copy(), hi[idx].copy()
    for near, nb in ((t < starts[idx] + tube_s, idx - 1), (t > ends[idx] - tube_s, idx + 1)):
        use = near & (nb >= 0) & (nb < starts.size)
        lo_ok[use] = np.minimum(lo_ok[use], lo[nb[use]])
        hi_ok[use] = np.maximum(hi_ok[use], hi[nb[use]])
    over = np.maximum(v - (hi_ok + tol), (lo_ok - tol) - v)
    worst = (0.0, 0.0, "")
    if over.size and over.max() > 0:
        j = int(np.argmax(over))
        worst = (float(over[j]), float(t[j]), f"{v[j]:.4g} outside the baseline's [{lo_ok[j]:.4g}, {hi_ok[j]:.4g}]")
    a = np.searchsorted(t, starts - tube_s - 1e-6)
    b = np.searchsorted(t, ends + tube_s + 1e-6, side="right")
    for i in range(starts.size):
        seg = v[a[i]:b[i]]
        if seg.size == 0:
            continue
        for miss, what in ((hi[i] - tol - seg.max(), f"max {seg.max():.4g}, the baseline's {hi[i]:.4g}"),
                           (seg.min() - (lo[i] + tol), f"min {seg.min():.4g}, the baseline's {lo[i]:.4g}")):
            if miss > worst[0]:
                worst = (float(miss), float(starts[i]), f"{what} not reached")
    return worst


def compare(base: Mapping[str, Any], summary: Mapping[str, Any], trace: Mapping[str, np.ndarray],
            e: Expect) -> tuple[list[Verdict], Changed]:
    """Verdicts per figure, for the switches and per signal; and, for the signals that
    changed beyond their tolerance, (interval starts, min, max, t, run, tolerance) for
    the plot."""
    out: list[Verdict] = []
    for key, tol in e.figure_tol.items():
        was, now = base["figures"].get(key), summary.get(key)
        if was is None and now is None:
            continue
        ok = was is not None and now is not None and abs(now - was) <= tol
        out.append(Verdict(f"baseline.{key}", "pass" if ok else "fail",
                           f"{now} now, {was} in the baseline (tolerance {tol:g})"))
    was_sw = [(f, t) for _, f, t in base["mode_switches"]]
    now_sw = [(s["from"], s["to"]) for s in summary["mode_switches"]]
    late = [abs(a[0] - b["t_s"]) for a, b in zip(base["mode_switches"], summary["mode_switches"], strict=False)]
    ok = was_sw == now_sw and all(d <= e.switch_time_tol_s for d in late)
    detail = (f"{len(now_sw)} switches as in the baseline, times within {e.switch_time_tol_s:g} s" if ok else
              f"now {', '.join(f'{a}->{b}' for a, b in now_sw) or 'none'} at "
              f"{[s['t_s'] for s in summary['mode_switches']]}, baseline "
              f"{', '.join(f'{a}->{b}' for a, b in was_sw) or 'none'} at {[s[0] for s in base['mode_switches']]}")
    out.append(Verdict("baseline.mode_switches", "pass" if ok else "fail", detail))
    bt = np.asarray(base["trace"]["t_s"], dtype=float)
    t_end = float(base["trace"]["t_end_s"])
    t_now = np.asarray(trace["t_s"], dtype=float)
    changed: Changed = {}
    step_s = float(np.median(np.diff(t_now))) if t_now.size > 1 else 0.0
    if t_now.size == 0 or abs(float(t_now[-1]) - t_end) > max(e.time_tol_s, step_s) + 1e-6:
        end = f"{float(t_now[-1]):g} s" if t_now.size else "empty"
        out.append(Verdict("baseline.duration", "fail", f"the run ends at {end}, the baseline at {t_end:g} s"))
        return out, changed
    for key, tol in e.signal_tol.items():
        lo = np.asarray(base["trace"][key]["min"], dtype=float)
        hi = np.asarray(base["trace"][key]["max"], dtype=float)
        v = np.asarray(trace[key], dtype=float)
        amount, at, what = _signal(bt, t_end, lo, hi, t_now, v, tol, e.time_tol_s)
        ok = amount <= 0
        out.append(Verdict(f"baseline.{key}", "pass" if ok else "fail",
                           f"within the baseline's envelope +- {tol:g} (time tube {e.time_tol_s:g} s)" if ok else
                           f"{what} at t={at:g} s: {amount:.4g} beyond the tolerance {tol:g}"))
        if not ok:
            changed[key] = (bt, lo, hi, t_now, v, tol)
    return out, changed
