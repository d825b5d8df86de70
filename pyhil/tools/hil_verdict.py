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

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

PASS, FAIL, INCONCLUSIVE = "PASS", "FAIL", "INCONCLUSIVE"
# A part that cannot run here at all (it needs root): named in the report, no failure
# even under --strict, which is about a machine's timing, not its permissions.
SKIPPED = "SKIPPED"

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


def worst(verdicts: Sequence[str]) -> str:
    """The verdict of a check made of parts: FAIL over INCONCLUSIVE over PASS; skipped
    parts do not count (all skipped is SKIPPED)."""
    for v in (FAIL, INCONCLUSIVE, PASS):
        if v in verdicts:
            return v
    return SKIPPED


def overall(verdicts: Sequence[str], strict: bool) -> bool:
    """True when the run passes: no FAIL, and under `strict` no INCONCLUSIVE either."""
    bad = {FAIL, INCONCLUSIVE} if strict else {FAIL}
    return not any(v in bad for v in verdicts)


# What the machine took from the controller, from two witnesses (pyhil/tools/hil.py):
# - stalls: a canary process on SCHED_FIFO 99 that wakes every 10 ms and reports each
#   wake-up more than 2 ms late. Above everyone, it is late only when nobody could
#   run: an emulated vCPU descheduled by the host, a late timer, the kernel's limit on
#   real-time tasks. A controller busy in a long task does not delay it.
# - delays: the controller's cumulative run_delay (/proc/PID/schedstat, time runnable
#   but waiting for a CPU) sampled at each turn of the rig's loop: time it waited
#   behind the rig or anything else.
# CPU time is no witness: in an emulated guest, time the host took is charged to
# whatever the guest was running.
Stall = tuple[float, float]  # (from_s, to_s)
Delay = tuple[float, int]  # (t_s, run_delay_ns)


@dataclass(frozen=True)
class MachineLog:
    stalls: Sequence[Stall] = ()
    delays: Sequence[Delay] = ()
    cpu: Sequence[tuple[float, int]] = ()  # (t_s, the controller's CPU time ns): hogged() only

    def shifted(self, t0: float) -> MachineLog:
        """The same log with times since t0."""
        return MachineLog([(a - t0, b - t0) for a, b in self.stalls], [(t - t0, d) for t, d in self.delays],
                          [(t - t0, c) for t, c in self.cpu])


def _waited_s(delays: Sequence[Delay], a: float, b: float) -> float:
    """The run delay added between the samples that bracket [a, b]."""
    if not delays:
        return 0.0
    times = [t for t, _ in delays]
    i = max(0, bisect.bisect_right(times, a) - 1)
    j = min(len(delays) - 1, bisect.bisect_left(times, b))
    return max(0, delays[j][1] - delays[i][1]) * 1e-9


def machine_lost_s(log: MachineLog, a: float, b: float) -> float:
    """The time (s) the machine held the controller off the CPU between a and b: the
    stalls' overlap with [a, b] plus the run delay it added."""
    stalled = sum(max(0.0, min(hi, b) - max(lo, a)) for lo, hi in log.stalls)
    return stalled + _waited_s(log.delays, a, b)


Gap = tuple[float, float, float]  # (from_s, to_s, machine_lost_s)


def controller_windows(times: Sequence[float], lo: float, hi: float, max_gap_s: float, log: MachineLog,
                       split_unexplained: bool = False) -> tuple[list[Window], list[Gap]]:
    """Like on_time_windows for the controller's own frames, but a gap splits a window
    only where the machine explains it (it held the controller for all of the gap beyond
    `max_gap_s`); the gaps it does not explain come back separately: the controller went
    silent by itself. The edges count as gaps too: from lo to the first frame, from the
    last to hi (no frame at all is one silence over [lo, hi]). With split_unexplained
    (a busy machine, whose witnesses may miss a loss) every gap splits."""
    inside = [t for t in times if lo <= t <= hi]
    unexplained: list[Gap] = []

    def explained(a: float, b: float) -> bool:
        if b - a <= max_gap_s:
            return True
        lost = machine_lost_s(log, a, b)
        if lost >= b - a - max_gap_s:
            return True
        unexplained.append((a, b, lost))
        return False

    edges = [lo, *inside, hi] if inside else [lo, hi]
    explained(edges[0], edges[1])
    windows: list[Window] = []
    start = None
    for prev, t in itertools.pairwise(inside):
        ok = explained(prev, t)  # and an unexplained gap recorded
        if t - prev <= max_gap_s or (not ok and not split_unexplained):
            start = prev if start is None else start
        elif start is not None:  # the gap ends the window
            windows.append((start, prev))
            start = None
    if inside:
        explained(edges[-2], edges[-1])
    if start is not None:
        windows.append((start, inside[-1]))
    unexplained.sort()
    return windows, unexplained


def hogged(log: MachineLog, min_s: float, share: float) -> list[Window]:
    """The stretches of at least min_s between two samples in which the controller used
    at least `share` of the wall time on the CPU while the canary saw no stall: a task
    that does not yield (on the one-vCPU VM it starves the rig, which then looks like a
    busy machine). CPU time the host took during a stall is charged to whoever ran, so
    a stretch with a stall is not counted."""
    out: list[Window] = []
    for (t0, c0), (t1, c1) in itertools.pairwise(log.cpu):
        busy = t1 - t0 >= min_s and (c1 - c0) * 1e-9 >= share * (t1 - t0)
        if busy and not any(lo < t1 and hi > t0 for lo, hi in log.stalls):
            out.append((t0, t1))
    return out


def explained_overruns(log: MachineLog, period_s: float, tol_s: float, merge_s: float = 0.001) -> int:
    """How many whole task periods the machine can have made the controller miss: its
    losses (stalls, and run delay spread over its sampling interval) merged where they
    come within merge_s of each other, each episode floor((lost + tol_s) / period_s). A
    controller that reports more missed them by itself (a task longer than its period)."""
    parts = [(lo, hi, hi - lo) for lo, hi in log.stalls]
    parts += [(t0, t1, (d1 - d0) * 1e-9) for (t0, d0), (t1, d1) in itertools.pairwise(log.delays) if d1 > d0]
    parts.sort()
    total, end, lost = 0, -math.inf, 0.0
    for lo, hi, amount in parts:
        if lo > end + merge_s:
            total += math.floor((lost + tol_s) / period_s) if lost > 0 else 0
            lost = 0.0
        lost += amount
        end = max(end, hi)
    return total + (math.floor((lost + tol_s) / period_s) if lost > 0 else 0)
