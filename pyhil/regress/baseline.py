"""Baselines: a compact record of a run (summary figures, energy-mode switches and a
decimated trace) kept in the repository, and the comparison of a later run with it.

A baseline is `SUITE/baselines/NAME.BUS.json` (BUS: `ideal`, or `sim` for every
frame-level run: `sim` and a CAN bus in lockstep give the same trace bit for bit).
`pyhil regress SUITE --update-baseline` writes them; a normal run compares with the
scenario's tolerances (`[expect.tolerance]`, defaults in pyhil.rig.expect) and
fails on a change larger than those, with a plot of the difference.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pyhil.rig.expect import FIGURE_TOL, SIGNAL_TOL, Expect, Verdict
from pyhil.rig.scenario import ScenarioError

FORMAT = 1
BASELINE_HZ = 1.0  # one point per second ...
MAX_POINTS = 600  # ... and no more than this per signal (longer runs are decimated more)


def bus_class(bus: str) -> str:
    return "ideal" if bus == "ideal" else "sim"


def baseline_path(suite: Path, name: str, bus: str) -> Path:
    return suite / "baselines" / f"{name}.{bus_class(bus)}.json"


def decimate(trace: Mapping[str, np.ndarray]) -> dict[str, list[float]]:
    t = trace["t_s"]
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    step_s = max(1.0 / BASELINE_HZ, span / MAX_POINTS)
    times = np.arange(float(t[0]), float(t[-1]) + 1e-9, step_s)
    idx = np.minimum(np.searchsorted(t, times - 1e-6), t.size - 1)
    out = {"t_s": [round(float(x), 2) for x in t[idx]]}
    for key in SIGNAL_TOL:
        out[key] = [round(float(x), 4) for x in trace[key][idx]]
    return out


def make(summary: Mapping[str, Any], trace: Mapping[str, np.ndarray], bus: str) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "scenario": summary["scenario"],
        "bus": bus_class(bus),
        "figures": {k: summary.get(k) for k in FIGURE_TOL},
        "mode_switches": [[s["t_s"], s["from"], s["to"]] for s in summary["mode_switches"]],
        "trace": decimate(trace),
    }


def write(path: Path, base: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(base, separators=(",", ":")) + "\n")


def read(path: Path) -> dict[str, Any]:
    try:
        base = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: unreadable baseline ({exc}); rewrite it with --update-baseline") from None
    if not isinstance(base, dict) or base.get("format") != FORMAT or "trace" not in base:
        raise ScenarioError(f"{path}: not a baseline of this version; rewrite it with --update-baseline")
    return base


def compare(base: Mapping[str, Any], summary: Mapping[str, Any], trace: Mapping[str, np.ndarray],
            e: Expect) -> tuple[list[Verdict], dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Verdicts per figure, for the switches and per signal; and, for the signals that
    changed beyond their tolerance, (t, baseline, now) for the plot."""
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
    changed: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    t_now = trace["t_s"]
    covered = bt <= t_now[-1] + 1e-6
    shifts = (0.0, -e.time_tol_s, e.time_tol_s)
    for key, tol in e.signal_tol.items():
        b = np.asarray(base["trace"][key], dtype=float)
        n = np.interp(bt, t_now, trace[key])
        # A tube in time too: an edge (an engine start) moved by a step or so is no change.
        diff = np.min([np.abs(np.interp(bt + d, t_now, trace[key]) - b) for d in shifts], axis=0)
        diff[~covered] = np.inf  # the run stopped before the baseline did
        worst = int(np.argmax(diff)) if diff.size else 0
        ok = diff.size == 0 or bool(diff[worst] <= tol)
        detail = ("run shorter than the baseline" if not covered.all() else
                  f"largest change {diff[worst]:.4g} at t={bt[worst]:g} s (tolerance {tol:g})" if diff.size else "")
        out.append(Verdict(f"baseline.{key}", "pass" if ok else "fail", detail))
        if not ok:
            changed[key] = (bt, b, n)
    return out, changed
