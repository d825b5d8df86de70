"""`pyhil` command line. User errors print one clear line and exit 2, never a traceback."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pyhil.can.dbc import DbcError
from pyhil.can.transport import CanRigError
from pyhil.controller import BindingError
from pyhil.plant.maps import DataFileError
from pyhil.rig.scenario import BUS_MODES, ScenarioError

USER_ERRORS = (BindingError, CanRigError, DbcError, DataFileError, ScenarioError, ValueError, OSError)


def cmd_run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from pyhil.report.run import write_report
    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.trace_hz:
        sc = replace(sc, trace_hz=args.trace_hz)
    bus = args.bus or sc.bus
    if bus not in BUS_MODES:
        from pyhil.can.transport import parse_bus

        parse_bus(bus)
    loop = Loop(sc, bus, attach=args.attach)
    bar = tqdm(total=round(loop.t_end), unit="sim-s", desc=f"{sc.name} [{bus}]", disable=args.quiet,
               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} sim-s [{elapsed}<{remaining}]")
    last = [0]

    def progress(t: float) -> None:
        n = int(t)
        if n > last[0]:
            bar.update(n - last[0])
            last[0] = n

    result = loop.run(args.out, progress)
    bar.close()
    s = result.summary
    if s.get("fault_verdicts") is not None:
        from pyhil.report.faults import verdict_lines

        print("\n".join(verdict_lines(s)))
    elif s["safety_violations"]:
        from pyhil.report.faults import safety_line

        print(safety_line(s))
    if not s["complete"]:
        print(f"interrupted at {s['sim_s']} s: partial trace and summary (complete=false) in {args.out}")
    report = None if args.no_report else write_report(args.out)
    print(f"{s['distance_km']:.2f} km, {s['fuel_L_per_100km']} L/100 km, {s['elec_kWh_per_100km']} kWh/100 km, "
          f"SoC {s['soc_initial_pct']:.1f} -> {s['soc_final_pct']:.1f} %, "
          f"{len(s['mode_switches'])} energy-mode switches, {s['sim_s'] / max(s['wall_s'], 1e-9):.0f}x real time")
    print(f"wrote {args.out}/summary.json, trace.csv" + (f", {report}" if report else ""))
    return 0 if s["complete"] else 130


def cmd_faults(args: argparse.Namespace) -> int:
    """Run fault scenarios; one line each, the checks of those that fail; exit 1 if any does."""
    from pyhil.report.faults import verdict_lines
    from pyhil.rig.runner import Loop
    from pyhil.rig.scenario import load_scenario

    paths = []
    for p in args.paths:
        paths += sorted(p.glob("*.toml")) if p.is_dir() else [p]
    if not paths:
        raise ValueError(f"no scenario files in {', '.join(map(str, args.paths))}")
    scenarios = [load_scenario(p) for p in paths]  # all checked before any runs
    failed = 0
    for path, sc in zip(paths, scenarios, strict=True):
        if not sc.faults:
            raise ValueError(f"{path}: no [[fault]] tables")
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pyhil", description="PHSB VCU rig and tools")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scenario closed-loop and write summary, trace and report")
    r.add_argument("scenario", type=Path)
    r.add_argument("--bus", help="ideal (signals), sim (DBC frames on a simulated bus), or a python-can "
                   "INTERFACE:CHANNEL[@BITRATE]: socketcan:vcan0, virtual:rig, slcan:/dev/ttyACM0@500000")
    r.add_argument("--attach", action="store_true", help="with a CAN bus: use the controller already on it")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--trace-hz", type=float, help="trace rate (default 10 Hz or the scenario's)")
    r.add_argument("--no-report", action="store_true", help="skip the plots and report.md")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    c = sub.add_parser("compare", help="the paper's Table 3 for two runs")
    c.add_argument("dir_a", type=Path)
    c.add_argument("dir_b", type=Path)
    c.add_argument("--samples", type=int, default=4000)
    c.add_argument("--seed", type=int, default=1)
    d = sub.add_parser("demo", help="scripted drive through every energy and work mode")
    d.add_argument("--record", type=Path, help="write the raw input vectors (CSV) here")
    d.add_argument("--outputs", type=Path, help="write the raw outputs (CSV) here")
    f = sub.add_parser("faults", help="run fault scenarios (scenarios/faults) and check what each expects")
    f.add_argument("paths", type=Path, nargs="*", default=[Path("scenarios/faults")],
                   help="scenario files or directories (default scenarios/faults)")
    f.add_argument("--bus", help="sim (default: the scenario's), or a python-can INTERFACE:CHANNEL")
    f.add_argument("--out", type=Path, default=Path("results/faults"))
    f.add_argument("--verbose", action="store_true", help="every check, also of passing scenarios")
    b = sub.add_parser("busload", help="worst-case periodic bus load of a DBC")
    b.add_argument("--dbc", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        if args.cmd == "run":
            return cmd_run(args)
        if args.cmd == "faults":
            return cmd_faults(args)
        if args.cmd == "compare":
            from pyhil.report.compare import compare, print_table

            print_table(compare(args.dir_a, args.dir_b, args.samples, args.seed), str(args.dir_a), str(args.dir_b))
            return 0
        if args.cmd == "demo":
            from pyhil.tools.demo import run

            return run(args.record, args.outputs)
        if args.cmd == "busload":
            from pyhil.can.busload import print_report

            return print_report(args.dbc)
    except USER_ERRORS as exc:
        print(f"pyhil: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
