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
from pyhil.rig.runner import REPORT_FILES, RUN_FILES
from pyhil.rig.scenario import BUS_MODES, Scenario, ScenarioError, load_scenario
from pyhil.rig.trace import read_trace

from . import baseline
from .junit import write_junit
from .report import html_report, markdown, plot_baseline_diff
from .results import ScenarioResult

REPORT_NAMES = ("junit.xml", "regress.md", "regress.html")
RUN_OUTPUT = {*RUN_FILES, *REPORT_FILES, "baseline_diff.png"}  # what a scenario's folder may hold


def _foreign(d: Path) -> list[str]:
    """Entries of a scenario's output folder that no run wrote (its bit-exactness run's
    folder, bit_exact_BUS, is a run's too)."""
    def ours(p: Path) -> bool:
        return p.is_file() and p.name in RUN_OUTPUT

    out: list[str] = []
    for p in sorted(d.iterdir()) if d.is_dir() else ():
        if p.is_dir() and p.name.startswith("bit_exact_"):
            out += [f"{p.name}/{x.name}" for x in sorted(p.iterdir()) if not ours(x)]
        elif not ours(p):
            out.append(p.name)
    return out


@dataclass(frozen=True)
class Job:
    path: Path  # absolute: a worker of another cluster has another working directory
    bus: str
    out_dir: Path  # absolute too
    report: bool = True
    lib: str | None = None  # the controller library the client found (workers use the same)


def _now() -> str:
    """JUnit's timestamp: UTC without a zone suffix (the strict schema refuses one)."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S")


def run_job(job: Job) -> dict[str, Any]:
    """One scenario run (in a worker process): its summary, or the error that stopped it."""
    from pyhil.controller.binding import load_library
    from pyhil.errors import UserError
    from pyhil.report.run import write_report
    from pyhil.rig.runner import Loop

    t0 = time.perf_counter()
    started = _now()
    try:
        result = Loop(load_scenario(job.path), job.bus, lib=load_library(job.lib)).run(job.out_dir)
        if job.report:
            write_report(job.out_dir)
    except UserError as exc:  # a bus error, a dead controller, a bad file: this scenario's error
        return {"job": job, "started": started, "wall_s": time.perf_counter() - t0, "error": str(exc)}
    return {"job": job, "started": started, "wall_s": time.perf_counter() - t0, "summary": result.summary}


def job_failed(job: Job, exc: BaseException) -> dict[str, Any]:
    """The result of a job that raised (a bug) or whose worker died (a crash in the
    controller library): an error of that scenario, the others go on."""
    return {"job": job, "started": _now(), "wall_s": 0.0, "error": f"{type(exc).__name__}: {exc}"}


def discover(suite: Path) -> list[Path]:
    if suite.is_file():
        return [suite]
    if not suite.is_dir():
        raise ScenarioError(f"{suite}: no such suite (a folder of scenario .toml files, or one file)")
    paths = sorted(suite.glob("*.toml"))
    if not paths:
        raise ScenarioError(f"{suite}: no scenario files (*.toml) in the suite")
    return paths


def read_signals(trace_csv: Path) -> dict[str, np.ndarray]:
    """The numeric signals the baseline keeps."""
    tr = read_trace(trace_csv)
    return {k: tr[k] for k in ("t_s", *SIGNAL_TOL)}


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
        self.suite, self.out, self.bus = suite.resolve(), out.resolve(), bus
        self.update = update_baseline
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self.interrupted = False
        from pyhil import resources
        from pyhil.controller.binding import load_library

        load_library()  # a missing controller library is a user error now, not in every worker
        self.lib = str(resources.library_path().resolve())
        self.paths = [p.resolve() for p in discover(suite)]
        self.scenarios = [load_scenario(p) for p in self.paths]  # every file checked before any run
        if bus is not None and bus not in BUS_MODES:
            from pyhil.can.transport import parse_bus

            parse_bus(bus)  # a malformed interface string is a user error now, not after the first run
        seen: dict[str, Path] = {}
        for path, sc in zip(self.paths, self.scenarios, strict=True):
            if sc.name in REPORT_NAMES:
                raise ScenarioError(f"{path}: scenario name {sc.name!r} is a report's file name in the output folder")
            if sc.name in seen:  # one output folder and one baseline per name
                raise ScenarioError(f"{path}: scenario name {sc.name!r} is also that of {seen[sc.name]}")
            seen[sc.name] = path
            if sc.faults and _bus_of(sc, bus) == "ideal":
                raise ScenarioError(f"{path}: scenario {sc.name} injects faults into frames: it needs a bus "
                                    "(its run.bus, or --bus sim)")
        self.baseline_dir = self.suite if self.suite.is_dir() else self.suite.parent

    def jobs(self) -> list[Job]:
        jobs = []
        for path, sc in zip(self.paths, self.scenarios, strict=True):
            bus = _bus_of(sc, self.bus)
            jobs.append(Job(path, bus, self.out / sc.name, lib=self.lib))
            other = (sc.expect or Expect()).bit_exact_with
            if other is not None and other != bus:
                jobs.append(Job(path, other, self.out / sc.name / f"bit_exact_{other}", report=False, lib=self.lib))
        return jobs

    def orphans(self) -> list[Path]:
        """Baselines of the suite that no scenario of this run has (a renamed scenario
        leaves its old one behind)."""
        d = self.baseline_dir / "baselines"
        if not self.suite.is_dir() or not d.is_dir():
            return []
        names = {sc.name for sc in self.scenarios}
        return sorted(p for p in d.glob("*.json") if p.name.rsplit(".", 2)[0] not in names)

    def _check_out(self) -> None:
        """Each scenario's output folder is emptied before its run: refuse one that holds
        anything a run did not write (`--out .` in a checkout with a scenario named docs)."""
        for sc in self.scenarios:
            d = self.out / sc.name
            if d.exists() and not d.is_dir():
                raise ScenarioError(f"{d} is a file: the output of scenario {sc.name} goes there; "
                                    "give another --out")
            foreign = _foreign(d)
            if foreign:
                raise ScenarioError(f"{d} holds files that no run wrote ({', '.join(foreign[:3])}"
                                    f"{', ...' if len(foreign) > 3 else ''}), and the folder is emptied for "
                                    f"scenario {sc.name}'s run: give another --out, or move them")

    def _clean(self) -> None:
        """No file of an earlier run may be taken for this one's: not a scenario's files,
        not the reports (a stale passing junit.xml would be published for a failed run).
        Called once the workers are there (a scheduler that cannot be reached deletes nothing)."""
        for name in REPORT_NAMES:
            (self.out / name).unlink(missing_ok=True)
        for sc in self.scenarios:
            shutil.rmtree(self.out / sc.name, ignore_errors=True)

    def run(self, on_done=None) -> list[ScenarioResult]:
        self._check_out()
        jobs = self.jobs()
        in_process = [j for j in jobs if j.bus in BUS_MODES]
        on_can = [j for j in jobs if j.bus not in BUS_MODES]
        done: dict[Path, dict[str, Any]] = {}

        def keep(r: dict[str, Any]) -> None:
            done[r["job"].out_dir] = r
            if on_done is not None:
                on_done(r)
            if r.get("summary", {}).get("complete") is False:
                raise KeyboardInterrupt  # Ctrl-C stopped this run: stop the suite too

        batch = run_jobs(run_job, in_process, self.workers, self.scheduler, keep, name="scenario",
                         on_error=job_failed, on_start=self._clean)
        self.interrupted = batch.interrupted
        try:
            for j in on_can if not self.interrupted else []:  # one controller program on the bus at a time
                keep(run_job(j))
        except KeyboardInterrupt:
            self.interrupted = True
        results = []
        for path, sc in zip(self.paths, self.scenarios, strict=True):
            bus = _bus_of(sc, self.bus)
            out_dir = self.out / sc.name
            if out_dir not in done:  # the suite was stopped before this one ran
                res = ScenarioResult(sc.name, path, bus, out_dir, _now())
                res.error = "not run: the suite was interrupted"
                results.append(res)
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
        signals = read_signals(out_dir / "trace.csv")
        res.verdicts = judge(e, summary, summary.get("energy_mode_first") or "none (no step ran)",
                             on_bus=bus != "ideal",
                             on_can=bus not in BUS_MODES)
        if e.bit_exact_with is not None:
            res.verdicts.append(self._bit_exact(e.bit_exact_with, bus, out_dir, done))
        bpath = baseline.baseline_path(self.baseline_dir, sc.name, bus)
        if self.update:
            if not summary.get("complete"):
                res.verdicts.append(Verdict("baseline", "fail", "the run did not complete: no baseline written"))
            elif not all(v.ok for v in res.verdicts):
                res.verdicts.append(Verdict("baseline", "fail", "the run fails its own criteria: no baseline "
                                            "written (fix the scenario or its [expect] first)"))
            else:
                baseline.write(bpath, baseline.make(summary, signals, bus, baseline.inputs(sc)))
                res.baseline_written = bpath
                res.verdicts.append(Verdict("baseline", "pass", f"written to {bpath}"))
        elif bpath.is_file():
            try:
                base = baseline.read(bpath)
            except ScenarioError as exc:  # this scenario's failure; the suite's reports still come
                base = {"scenario": None, "bus": None, "damaged": str(exc)}
            if "damaged" in base:
                res.verdicts.append(Verdict("baseline", "fail", base["damaged"]))
            elif (base["scenario"], base["bus"]) != (sc.name, baseline.bus_class(bus)):
                res.verdicts.append(Verdict("baseline", "fail", f"{bpath} records scenario {base['scenario']!r} "
                                            f"on {base['bus']}, not {sc.name!r} on {baseline.bus_class(bus)}: "
                                            "rewrite it with --update-baseline"))
            else:
                edited = baseline.changed_inputs(base, baseline.inputs(sc))
                if edited:
                    res.verdicts.append(Verdict("baseline.inputs", "fail", "the scenario changed since its baseline "
                                                f"({'; '.join(edited)}): if intended, rewrite the baseline with "
                                                "--update-baseline"))
                verdicts, changed = baseline.compare(base, summary, signals, e)
                res.verdicts += verdicts
                if changed:
                    png = plot_baseline_diff(out_dir / "baseline_diff.png", sc.name, changed)
                    res.plots.append(("Change against the baseline", png))
        elif bpath.parent.is_dir():  # a suite with baselines: each scenario must have its own
            res.verdicts.append(Verdict("baseline", "fail", f"no baseline {bpath}: record it with "
                                        f"`pyhil regress {path}{' --bus ' + self.bus if self.bus else ''} "
                                        "--update-baseline`"))
        else:
            res.verdicts.append(Verdict("baseline", "skip", f"the suite keeps no baselines ({bpath.parent})"))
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
