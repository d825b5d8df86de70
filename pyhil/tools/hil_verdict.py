"""Verdicts of the HIL checks that run on the wall clock (`pyhil hil`: realtime, port).

A check on the wall clock tests the controller only while the machine kept time: a rig
that sent its 10 ms bursts 100 ms late, or a controller process held off the CPU, makes
the controller's inputs time out, and its safe reaction (no torque) is then correct. So
such a check first finds when both sides were on time (`on_time_windows`), judges the
controller there, and is INCONCLUSIVE, not FAIL, when the machine never gave it a long
enough stretch: a loaded machine must not fail the regression (CI shares its cores),
and must not pass it silently either (the report names every inconclusive part, and
`pyhil hil --strict` counts them as failures).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

PASS, FAIL, INCONCLUSIVE = "PASS", "FAIL", "INCONCLUSIVE"

Window = tuple[float, float]


def on_time_windows(times: Sequence[float], lo: float, hi: float, max_gap_s: float) -> list[Window]:
    """The stretches of [lo, hi] over which events at `times` (sorted, seconds) came at
    most `max_gap_s` apart; a stretch starts and ends at an event."""
    inside = [t for t in times if lo <= t <= hi]
    windows: list[Window] = []
    start = None
    for prev, t in itertools.pairwise(inside):
        if t - prev <= max_gap_s:
            start = prev if start is None else start
        elif start is not None:
            windows.append((start, prev))
            start = None
    if start is not None:
        windows.append((start, inside[-1]))
    return windows


def intersect(a: Sequence[Window], b: Sequence[Window]) -> list[Window]:
    """The stretches covered by a window of `a` and one of `b` (each list sorted and
    without overlaps, as on_time_windows gives them)."""
    out: list[Window] = []
    i = j = 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if lo < hi:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


def longest(windows: Sequence[Window]) -> float:
    """The length of the longest window (s), 0 without one."""
    return max((hi - lo for lo, hi in windows), default=0.0)


def verdict(failed: Sequence[str], unsure: Sequence[str]) -> dict:
    """A check's verdict from what it found wrong (`failed`) and what the machine did
    not let it judge (`unsure`): FAIL if anything failed, else INCONCLUSIVE if anything
    could not be judged, else PASS. `pass` is True for PASS only."""
    v = FAIL if failed else INCONCLUSIVE if unsure else PASS
    return {"verdict": v, "pass": v == PASS, "why": "; ".join(failed), "inconclusive": "; ".join(unsure)}


def overall(verdicts: Sequence[str], strict: bool) -> bool:
    """True when the run passes: no FAIL, and under `strict` no INCONCLUSIVE either."""
    bad = {FAIL, INCONCLUSIVE} if strict else {FAIL}
    return not any(v in bad for v in verdicts)
