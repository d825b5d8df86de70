#!/usr/bin/env python3
"""MISRA C:2012 check of the portable core with cppcheck's misra addon (make lint).

Fails on any finding of a required or mandatory rule. Advisory rules that the core
deviates from are listed in DEVIATIONS with the reason (docs/safety.md repeats them);
their findings are counted and printed, not failed. An advisory rule not listed fails
too, so a new kind of finding gets a decision.

    python firmware/tools/misra.py [--cppcheck cppcheck] [--core firmware/vcu_c/core]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

# MISRA C:2012 (with amendment 1) advisory rules; every other rule is required or mandatory.
ADVISORY = {
    "1.2", "2.3", "2.4", "2.5", "2.6", "2.7", "4.2", "5.9", "8.7", "8.9", "8.11", "8.13", "10.5", "11.4",
    "11.5", "12.1", "12.3", "12.4", "13.3", "13.4", "15.1", "15.4", "15.5", "17.5", "17.8", "18.5", "19.2",
    "20.1", "20.5", "20.10", "21.12",
}

DEVIATIONS = {
    "2.4": "unused tags: enum tags name the types the bindings mirror",
    "2.5": "unused macros: the generated codec defines identifiers, lengths, cycle times and raw "
           "ranges of every message for ports and tools; the core uses some",
    "8.7": "external linkage: the public API is called by the ports, outside the core",
    "8.9": "block-scope table: the calibration rule table is built from the calibration it checks",
    "10.5": "casts of comparison results to uint8_t: the core's boolean type is uint8_t (no stdbool)",
    "12.1": "precedence: the remaining cases are `a - b` inside comparisons and sums of products, "
            "kept readable",
    "15.5": "early returns: argument checks return an error code first (as libcanard does)",
}

FINDING = re.compile(r"^(?P<file>[^:]+):(?P<line>\d+):\d+: .*\[misra-c2012-(?P<rule>[\d.]+)\]")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cppcheck", default="cppcheck")
    ap.add_argument("--core", type=Path, default=Path(__file__).resolve().parents[1] / "vcu_c" / "core")
    args = ap.parse_args(argv)
    if shutil.which(args.cppcheck) is None:
        print(f"misra: {args.cppcheck} missing: apt-get install cppcheck", file=sys.stderr)
        return 2
    sources = sorted(str(p) for p in args.core.glob("*.c")) + sorted(str(p) for p in args.core.glob("gen/*.c"))
    r = subprocess.run([args.cppcheck, "--quiet", "--std=c99", "--addon=misra", "--inline-suppr",
                        "--suppress=missingIncludeSystem", f"-I{args.core}", f"-I{args.core / 'gen'}", *sources],
                       capture_output=True, text=True, check=False)
    findings = [m for m in (FINDING.match(line) for line in r.stderr.splitlines()) if m]
    if r.returncode != 0 or (not findings and "misra" not in r.stderr and r.stderr.strip()):
        print(r.stderr, file=sys.stderr)
        print("misra: cppcheck failed", file=sys.stderr)
        return 2
    by_rule = Counter(m["rule"] for m in findings)
    failing = [m for m in findings if m["rule"] not in DEVIATIONS]
    required = sum(n for rule, n in by_rule.items() if rule not in ADVISORY)
    advisory = sum(n for rule, n in by_rule.items() if rule in ADVISORY)
    for rule, n in sorted(by_rule.items(), key=lambda kv: [int(x) for x in kv[0].split(".")]):
        kind = "advisory" if rule in ADVISORY else "REQUIRED"
        why = DEVIATIONS.get(rule, "NOT ALLOWED")
        print(f"misra: rule {rule:5s} {kind:8s} {n:4d}  {why}")
    for m in failing:
        print(f"misra: {m['file']}:{m['line']}: rule {m['rule']} {'(advisory, no deviation recorded)' if m['rule'] in ADVISORY else '(required)'}")
    print(f"misra: {len(sources)} files, {required} required-rule findings, {advisory} advisory "
          f"({len(by_rule)} rules), {len(failing)} not allowed")
    return 1 if failing else 0


if __name__ == "__main__":
    sys.exit(main())
