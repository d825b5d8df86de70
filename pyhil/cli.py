"""`pyhil` command line: the rig's runs and reports, and the developer tools.

An error the user can fix (pyhil.errors.UserError: a bad scenario or data file, a bus
that cannot be opened, a library not built) prints one line, `pyhil: error: ...`, and
exits 2. Anything else is a bug and keeps its traceback. Results go to stdout,
diagnostics through `logging` to stderr (--log-level).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from pyhil import __version__
from pyhil.argtypes import output_dir
from pyhil.errors import UserError

log = logging.getLogger("pyhil")

# --trace-hz: as a scenario's run.trace_hz (pyhil.rig.scenario); at most one row per
# 10 ms step.
TRACE_HZ_MIN, TRACE_HZ_MAX = 0.1, 100.0
COMPARE_SAMPLES_MIN = 2  # a correlation needs two instants


def _trace_hz(text: str) -> float:
    try:
        hz = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not TRACE_HZ_MIN <= hz <= TRACE_HZ_MAX:
        raise argparse.ArgumentTypeError(f"{text} Hz outside [{TRACE_HZ_MIN:g}, {TRACE_HZ_MAX:g}] Hz "
                                         "(at most one row per 10 ms step)")
    return hz


def _samples(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < COMPARE_SAMPLES_MIN:
        raise argparse.ArgumentTypeError(f"{n}: at least {COMPARE_SAMPLES_MIN} instants are needed")
    return n


def cmd_run(args: argparse.Namespace) -> int:
    import datetime
    from dataclasses import replace

    from tqdm import tqdm

    from pyhil.report.faults import safety_line, verdict_lines
    from pyhil.report.run import run_warnings, write_report
    from pyhil.rig.runner import Loop, check_bus
    from pyhil.rig.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.trace_hz is not None:
        sc = replace(sc, trace_hz=args.trace_hz)
    bus = args.bus or sc.bus
    check_bus(bus)  # before anything is written
    loop = Loop(sc, bus, attach=args.attach)
    # No progress bar where nobody watches it (a pipe, a log file, CI).
    bar = tqdm(total=round(loop.t_end), unit="sim-s", desc=f"{sc.name} [{bus}]",
               disable=args.quiet or not sys.stderr.isatty(),
               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} sim-s [{elapsed}<{remaining}]")
    last = [0]

    def progress(t: float) -> None:
        n = int(t)
        if n > last[0]:
            bar.update(n - last[0])
            last[0] = n

    started = datetime.datetime.now(datetime.UTC)  # the trace's start, for trace.mf4
    try:
        result = loop.run(args.out, progress)
    finally:
        bar.close()
    s = result.summary
    if s.get("fault_verdicts") is not None:
        print("\n".join(verdict_lines(s)))
    elif s["safety_violations"]:
        print(safety_line(s))
    if s.get("range_errors"):
        log.warning("%d values outside their DBC signal's range were sent saturated (bus_stats.json: "
                    "range_errors)", s["range_errors"])
    if not s["complete"]:
        log.warning("interrupted at %s s: partial trace and summary (complete=false) in %s", s["sim_s"], args.out)
    for note in run_warnings(s):
        log.warning("warning: %s", note)
    written = "summary.json, trace.csv"
    if args.trace_format == "mf4":
        from pyhil.rig.mdf import write_mdf

        write_mdf(args.out / "trace.csv", args.out / "trace.mf4", f"pyhil run {sc.name} on {bus}", started)
        written += ", trace.mf4"
    report = None if args.no_report else write_report(args.out)
    def per_100km(v) -> str:  # None: no distance driven
        return "-" if v is None else f"{v:.3f}"

    n_sw = len(s["mode_switches"])
    print(f"{s['distance_km']:.2f} km, {per_100km(s['fuel_L_per_100km'])} L/100 km, "
          f"{per_100km(s['elec_kWh_per_100km'])} kWh/100 km, "
          f"SoC {s['soc_initial_pct']:.1f} -> {s['soc_final_pct']:.1f} %, "
          f"{n_sw} energy-mode switch{'' if n_sw == 1 else 'es'}, {s['sim_s'] / max(s['wall_s'], 1e-9):.0f}x real time")
    print(f"wrote in {args.out}: {written}" + (f", {report.name}" if report else ""))
    if not s["complete"]:
        return 130
    # Like `pyhil faults` and `pyhil regress`: a run whose own verdict failed is no success.
    failed = (bool(s["safety_violations"]) or (s.get("fault_verdicts") is not None and not s.get("faults_pass"))
              or s.get("battery_empty_at_s") is not None)
    return 1 if failed else 0


def cmd_faults(args: argparse.Namespace) -> int:
    """Run fault scenarios; one line each, the checks of those that fail; exit 1 if any does."""
    from pyhil.report.faults import verdict_lines
    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    paths = []
    for p in args.paths:
        paths += sorted(p.glob("*.toml")) if p.is_dir() else [p]
    if not paths:
        raise UserError(f"no scenario files in {', '.join(map(str, args.paths))}")
    scenarios = [load_scenario(p) for p in paths]  # all checked before any runs
    for path, sc in zip(paths, scenarios, strict=True):
        if not sc.faults:
            raise UserError(f"{path}: no [[fault]] tables")
    failed = 0
    for path, sc in zip(paths, scenarios, strict=True):
        s = Loop(sc, args.bus or sc.bus).run(args.out / path.stem).summary
        ok = s.get("faults_pass", False)
        failed += not ok
        n = len(s["fault_verdicts"])
        good = sum(v["pass"] for v in s["fault_verdicts"])
        print(f"{'PASS' if ok else 'FAIL'} {path.stem}: {good}/{n} faults as expected, "
              f"{s['safety_violations']} safety violations")
        if not ok or args.verbose:
            print("\n".join("    " + x for x in verdict_lines(s)))
    print(f"{len(paths) - failed}/{len(paths)} fault scenarios pass; summaries in {args.out}")
    return 1 if failed else 0


def cmd_regress(args: argparse.Namespace) -> int:
    """A suite: every scenario judged by its criteria and baseline; exit 1 if any fails."""
    from pyhil.regress.suite import Regression

    out = args.out or Path("results/regress") / (args.suite.stem if args.suite.is_file() else args.suite.name)
    reg = Regression(args.suite, out, bus=args.bus, update_baseline=args.update_baseline, workers=args.workers,
                     scheduler=args.scheduler)
    print(f"regress: {len(reg.scenarios)} scenario{'' if len(reg.scenarios) == 1 else 's'} of {args.suite}"
          f"{' on ' + args.bus if args.bus else ''}, output in {out}", flush=True)

    def done(r: dict) -> None:
        j = r["job"]
        what = "error: " + r["error"] if "error" in r else f"ran in {r['wall_s']:.1f} s"
        log.info("  %s [%s]: %s", j.out_dir.relative_to(reg.out), j.bus, what)

    results = reg.run(done)
    paths = reg.write(results)
    for r in results:
        print(f"{'PASS' if r.ok else 'FAIL'} {r.name}: {sum(v.status == 'pass' for v in r.verdicts)} passed, "
              f"{len(r.failures)} failed, {sum(v.status == 'skip' for v in r.verdicts)} skipped"
              + (f" (error: {r.error})" if r.error else ""))
        for v in r.failures:
            print(f"    {v.name}: {v.detail}")
    for p in reg.orphans():
        log.warning("baseline without a scenario in this suite (renamed or removed? delete it): %s", p)
    good = sum(r.ok for r in results)
    print(f"{good}/{len(reg.scenarios)} scenarios pass; {paths['junit']}, {paths['markdown']}, {paths['html']}")
    if reg.interrupted:
        log.warning("interrupted: the scenarios not run are errors in the reports")
        return 130
    return 0 if good == len(reg.scenarios) else 1


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: at least 1")
    return n


def cmd_compare(args: argparse.Namespace) -> int:
    from pyhil.report.compare import compare, print_table

    print_table(compare(args.dir_a, args.dir_b, args.samples, args.seed), str(args.dir_a), str(args.dir_b))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from pyhil.tools.demo import run

    return run(args.record, args.outputs)


def cmd_busload(args: argparse.Namespace) -> int:
    from pyhil.can.busload import print_report

    return print_report(args.dbc)


def _tool(name: str):
    """A developer tool's run(args), imported when it runs."""

    def call(args: argparse.Namespace) -> int:
        import importlib

        return importlib.import_module(f"pyhil.tools.{name}").run(args)

    return call


BUS_HELP = ("ideal (signals straight to the controller), sim (DBC frames on the in-process simulated bus), "
            "or a python-can INTERFACE:CHANNEL[@BITRATE] such as socketcan:vcan0, virtual:rig, "
            "slcan:/dev/ttyACM0@500000 (default: the scenario's run.bus)")


def build_parser() -> argparse.ArgumentParser:
    from pyhil.tools import bench, golden, hil, mutation, prove

    ap = argparse.ArgumentParser(prog="pyhil", description="PHSB VCU rig and tools")
    ap.add_argument("--version", action="version", version=f"pyhil {__version__}")
    ap.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default="info",
                    help="diagnostics on stderr from this level on (default info)")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run a scenario closed-loop and write summary, trace and report")
    r.add_argument("scenario", type=Path, help="the scenario file (TOML, see scenarios/)")
    r.add_argument("--bus", help=BUS_HELP)
    r.add_argument("--attach", action="store_true", help="with a CAN bus: use the controller already on it")
    r.add_argument("--out", type=output_dir, required=True, help="output directory (created; this run's files replace "
                   "those of an earlier run)")
    r.add_argument("--trace-hz", type=_trace_hz, metavar="HZ",
                   help=f"trace.csv rate, {TRACE_HZ_MIN:g} to {TRACE_HZ_MAX:g} Hz (default: the scenario's, else 10)")
    r.add_argument("--trace-format", choices=("csv", "mf4"), default="csv",
                   help="mf4: also trace.mf4 (ASAM MDF 4, units, modes as text; needs asammdf, "
                   "pip install 'pyhil[mdf]'); trace.csv is always written (default csv)")
    r.add_argument("--no-report", action="store_true", help="skip the plots and report.md")
    r.add_argument("--quiet", action="store_true", help="no progress bar (there is none when stderr is no terminal)")
    r.set_defaults(func=cmd_run)

    c = sub.add_parser("compare", help="the paper's Table 3 for two runs")
    c.add_argument("dir_a", type=Path, help="the first run's output directory (with trace.csv)")
    c.add_argument("dir_b", type=Path, help="the second run's output directory")
    c.add_argument("--samples", type=_samples, default=4000,
                   help=f"random instants compared (at least {COMPARE_SAMPLES_MIN}; default 4000)")
    c.add_argument("--seed", type=int, default=1, help="seed of the random instants (default 1)")
    c.set_defaults(func=cmd_compare)

    d = sub.add_parser("demo", help="scripted drive through every energy and work mode")
    d.add_argument("--record", type=Path, help="write the raw input vectors (CSV) here")
    d.add_argument("--outputs", type=Path, help="write the raw outputs (CSV) here")
    d.set_defaults(func=cmd_demo)

    f = sub.add_parser("faults", help="run fault scenarios (scenarios/faults) and check what each expects")
    f.add_argument("paths", type=Path, nargs="*", default=[Path("scenarios/faults")],
                   help="scenario files or directories (default scenarios/faults)")
    f.add_argument("--bus", help="sim (default: the scenario's), or a python-can INTERFACE:CHANNEL")
    f.add_argument("--out", type=output_dir, default="results/faults",
                   help="where each scenario's outputs go, one directory each (default results/faults)")
    f.add_argument("--verbose", action="store_true", help="every check, also of passing scenarios")
    f.set_defaults(func=cmd_faults)

    g = sub.add_parser("regress", help="a scenario suite with pass criteria and baselines: JUnit XML, Markdown "
                       "and HTML reports; exit 0 only if everything passes (docs/regression.md)")
    g.add_argument("suite", type=Path, help="a folder of scenario .toml files (or one file)")
    g.add_argument("--bus", help="override every scenario's bus: ideal, sim, or a python-can INTERFACE:CHANNEL "
                   "(socketcan:vcan0: the controller program, one scenario at a time)")
    g.add_argument("--out", type=output_dir, help="output folder (default results/regress/SUITE)")
    g.add_argument("--update-baseline", action="store_true",
                   help="write each scenario's baseline (SUITE/baselines/) instead of comparing with it")
    g.add_argument("--workers", type=_workers, help="parallel in-process runs (default: the number of cores)")
    g.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a local cluster)")
    g.set_defaults(func=cmd_regress)

    b = sub.add_parser("busload", help="worst-case periodic bus load of a DBC")
    b.add_argument("--dbc", type=Path, default=None, help="the DBC (default: the package's pyhil/can/phsb.dbc)")
    b.set_defaults(func=cmd_busload)

    for name, mod, text in (
        ("hil", hil, "the HIL regression on a SocketCAN interface (make hil)"),
        ("golden", golden, "golden vectors: the core on the emulated Cortex-M4, bit for bit (make mcu-test)"),
        ("bench", bench, "instructions per step, rig speed, ARM sizes (make bench)"),
        ("mutation", mutation, "mutation testing of the strategy and safety code (make mutation)"),
        ("prove", prove, "Frama-C over the core: EVA with 0 alarms for any call sequence (make prove)"),
    ):
        t = sub.add_parser(name, help=text, description=(mod.__doc__ or text).split("\n\n")[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(t)
        t.set_defaults(func=_tool(name))
    return ap


class _Stderr(logging.Handler):
    """Writes to whatever sys.stderr is when a record comes (tests capture it)."""

    def emit(self, record: logging.LogRecord) -> None:
        sys.stderr.write(self.format(record) + "\n")


def _log_to_stderr(level: str) -> None:
    """pyhil's own diagnostics on stderr; not the root logger, so that the libraries'
    (Dask's connection chatter) stay quiet."""
    logger = logging.getLogger("pyhil")
    logger.setLevel(level)
    logger.propagate = False
    if not any(isinstance(h, _Stderr) for h in logger.handlers):
        h = _Stderr()
        h.setFormatter(logging.Formatter("pyhil: %(message)s"))
        logger.addHandler(h)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _log_to_stderr(args.log_level.upper())
    try:
        return args.func(args)
    except UserError as exc:
        print(f"pyhil: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # A Ctrl-C that a command does not handle itself (a second one while a parallel
        # run shuts its cluster down): the shell's status for it, no traceback.
        print("\npyhil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
