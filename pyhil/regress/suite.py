"""`pyhil regress SUITE`: every scenario of a folder, judged by its `[expect]` criteria
and against its baseline; JUnit XML, Markdown and HTML reports; exit 0 only if all pass.

    pyhil regress scenarios/regression                      # in-process, the scenarios' buses
    pyhil regress scenarios/regression --update-baseline    # record the baselines
    pyhil regress scenarios/regression --bus socketcan:vcan0  # with the controller binary

In-process runs (`ideal`, `sim`) go in parallel over the local cores (Dask, pyhil.parallel);
runs on a CAN interface one at a time (one controller program on the bus).
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from pyhil.parallel import run_jobs
from pyhil.rig.expect import SIGNAL_TOL, Expect, Verdict, judge
from pyhil.rig.scenario import BUS_MODES, Scenario, ScenarioError, load_scenario
from pyhil.rig.trace import read_trace

from . import baseline
from .junit import write_junit
from .report import html_report, markdown, plot_baseline_diff
from .results import ScenarioResult


@dataclass(frozen=True)
class Job:
    path: Path
    bus: str
    out_dir: Path
    report: bool = True


def run_job(job: Job) -> dict[str, Any]:
    """One scenario run (in a worker process): its summary, or the error that stopped it."""
    from pyhil.can.transport import CanRigError
    from pyhil.report.run import write_report
    from pyhil.rig.runner import Loop

    t0 = time.perf_counter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    try:
        result = Loop(load_scenario(job.path), job.bus).run(job.out_dir)
    except CanRigError as exc:
        return {"job": job, "started": started, "wall_s": time.perf_counter() - t0, "error": str(exc)}
    if job.report:
        write_report(job.out_dir)
    return {"job": job, "started": started, "wall_s": time.perf_counter() - t0, "summary": result.summary}


def discover(suite: Path) -> list[Path]:
    if suite.is_file():
        return [suite]
    if not suite.is_dir():
        raise ScenarioError(f"{suite}: no such suite (a folder of scenario .toml files, or one file)")
    paths = sorted(suite.glob("*.toml"))
    if not paths:
        raise ScenarioError(f"{suite}: no scenario files (*.toml) in the suite")
    return paths


def read_signals(trace_csv: Path) -> tuple[dict[str, np.ndarray], str]:
    """The numeric signals the baseline keeps, and the energy mode of the first row."""
    tr = read_trace(trace_csv)
    return {k: tr[k] for k in ("t_s", *SIGNAL_TOL)}, str(tr["energy_mode"][0])


def first_difference(a: Path, b: Path) -> str | None:
    """None when the two traces are equal line for line; else where they first differ."""
    with a.open(encoding="utf-8") as fa, b.open(encoding="utf-8") as fb:
        header = fa.readline().rstrip("\n").split(",")
        if fb.readline().rstrip("\n").split(",") != header:
            return "the two traces have different columns"
        for n, (la, lb) in enumerate(zip(fa, fb, strict=False), start=2):
            if la != lb:
                ca, cb = la.rstrip("\n").split(","), lb.rstrip("\n").split(",")
                col = next((k for k, (x, y) in enumerate(zip(ca, cb, strict=False)) if x != y), 0)
                return f"row {n} (t={ca[0]} s), column {header[col]}: {ca[col]} vs {cb[col]}"
        rest_a, rest_b = fa.read(), fb.read()
    return None if rest_a == rest_b else "one trace is longer"


def _bus_of(sc: Scenario, bus: str | None) -> str:
    return bus or sc.bus


class Regression:
    """One suite on one bus choice; `run()` returns the results, `write()` the reports."""

    def __init__(self, suite: Path, out: Path, bus: str | None = None, update_baseline: bool = False,
                 workers: int | None = None, scheduler: str | None = None) -> None:
        self.suite, self.out, self.bus = suite, out, bus
        self.update = update_baseline
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        from pyhil.controller.binding import load_library

        load_library()  # a missing controller library is a user error now, not in every worker
        self.paths = discover(suite)
        self.scenarios = [load_scenario(p) for p in self.paths]  # every file checked before any run
        if bus is not None and bus not in BUS_MODES:
            from pyhil.can.transport import parse_bus

            parse_bus(bus)  # a malformed interface string is a user error now, not after the first run
        self.baseline_dir = suite if suite.is_dir() else suite.parent

    def jobs(self) -> list[Job]:
        jobs = []
        for path, sc in zip(self.paths, self.scenarios, strict=True):
            bus = _bus_of(sc, self.bus)
            jobs.append(Job(path, bus, self.out / sc.name))
            other = (sc.expect or Expect()).bit_exact_with
            if other is not None and other != bus:
                jobs.append(Job(path, other, self.out / sc.name / f"bit_exact_{other}", report=False))
        return jobs

    def run(self, on_done=None) -> list[ScenarioResult]:
        jobs = self.jobs()
        for sc in self.scenarios:  # no file of an earlier run may be taken for this one's
            shutil.rmtree(self.out / sc.name, ignore_errors=True)
        in_process = [j for j in jobs if j.bus in BUS_MODES]
        on_can = [j for j in jobs if j.bus not in BUS_MODES]
        done: dict[Path, dict[str, Any]] = {}

        def keep(r: dict[str, Any]) -> None:
            done[r["job"].out_dir] = r
            if on_done is not None:
                on_done(r)

        run_jobs(run_job, in_process, self.workers, self.scheduler, keep, name="scenario")
        for j in on_can:  # one controller program on the bus at a time
            keep(run_job(j))
        results = []
        for path, sc in zip(self.paths, self.scenarios, strict=True):
            bus = _bus_of(sc, self.bus)
            out_dir = self.out / sc.name
            if out_dir not in done:  # interrupted before this one ran
                continue
            results.append(self._judge(path, sc, bus, out_dir, done))
        return results

    def _judge(self, path: Path, sc: Scenario, bus: str, out_dir: Path,
               done: dict[Path, dict[str, Any]]) -> ScenarioResult:
        r = done[out_dir]
        res = ScenarioResult(sc.name, path, bus, out_dir, r["started"], r["wall_s"])
        if "error" in r:
            res.error = r["error"]
            return res
        e = sc.expect or Expect()
        summary = r["summary"]
        signals, trace_mode = read_signals(out_dir / "trace.csv")
        first_mode = summary.get("energy_mode_first") or trace_mode  # the trace's first row: before any step
        res.verdicts = judge(e, summary, first_mode, on_bus=bus != "ideal")
        if e.bit_exact_with is not None:
            res.verdicts.append(self._bit_exact(e.bit_exact_with, bus, out_dir, done))
        bpath = baseline.baseline_path(self.baseline_dir, sc.name, bus)
        if self.update:
            if summary.get("complete"):
                baseline.write(bpath, baseline.make(summary, signals, bus))
                res.baseline_written = bpath
                res.verdicts.append(Verdict("baseline", "pass", f"written to {bpath}"))
            else:
                res.verdicts.append(Verdict("baseline", "fail", "the run did not complete: no baseline written"))
        elif bpath.is_file():
            verdicts, changed = baseline.compare(baseline.read(bpath), summary, signals, e)
            res.verdicts += verdicts
            if changed:
                png = plot_baseline_diff(out_dir / "baseline_diff.png", sc.name, changed)
                res.plots.append(("Change against the baseline", png))
        else:
            res.verdicts.append(Verdict("baseline", "skip",
                                        f"no baseline {bpath} (record one with --update-baseline)"))
        res.plots += [(t, out_dir / f) for t, f in (("Velocity", "velocity.png"), ("SoC and energy mode",
                                                                                  "soc_mode.png"))
                      if (out_dir / f).is_file()]
        return res

    def _bit_exact(self, other: str, bus: str, out_dir: Path, done: dict[Path, dict[str, Any]]) -> Verdict:
        if other == bus:
            return Verdict(f"bit_exact_with_{other}", "skip", f"the run is on {bus} itself")
        o = done.get(out_dir / f"bit_exact_{other}")
        if o is None or "error" in o:
            return Verdict(f"bit_exact_with_{other}", "fail",
                           f"the {other} run failed: {o['error'] if o else 'did not run'}")
        diff = first_difference(out_dir / "trace.csv", out_dir / f"bit_exact_{other}" / "trace.csv")
        return Verdict(f"bit_exact_with_{other}", "pass" if diff is None else "fail",
                       f"trace equal to the {other} run, line for line" if diff is None else
                       f"differs from the {other} run at {diff}")

    def write(self, results: list[ScenarioResult]) -> dict[str, Path]:
        name = self.suite.stem if self.suite.is_file() else self.suite.name
        bus = self.bus or "scenario's own"
        junit = self.out / "junit.xml"
        write_junit(junit, name, results)
        return {"junit": junit, "markdown": markdown(self.out, name, bus, results),
                "html": html_report(self.out, name, bus, results)}
