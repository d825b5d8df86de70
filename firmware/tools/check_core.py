#!/usr/bin/env python3
"""Fail the build if the firmware core uses floating point, the heap, the OS, or recursion.

Compiler flags alone prove nothing: under -mgeneral-regs-only (x86-64) or
-mfloat-abi=soft (ARM) GCC turns float code into calls to soft-float helpers
(__adddf3, __gedf2, __aeabi_dmul, ...). So this reads the core library's undefined
symbols and allows only the integer runtime helpers and memory block functions that
any C compiler may emit. Recursion is read from GCC's -fcallgraph-info files.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

FLOAT_HELPER = re.compile(
    r"^__(aeabi_(f|d)\w*|aeabi_\w*2(f|d)|\w*(sf|df|tf|xf|hf|bf)\d?|\w*float\w*|\w*fix\w*)$"
)
ALLOWED = re.compile(
    r"^(memcpy|memset|memmove|_GLOBAL_OFFSET_TABLE_|__stack_chk_fail|__stack_chk_guard"
    r"|__aeabi_(l|ul)divmod|__aeabi_(u)?idiv(mod)?|__aeabi_lmul|__aeabi_ll(sl|sr)|__aeabi_lasr"
    r"|__aeabi_mem(cpy|set|move|clr)[48]?|__aeabi_lcmp|__aeabi_ulcmp"
    r"|__(u)?(div|mod)di3|__(u)?divmoddi4|__muldi3|__ashldi3|__lshrdi3|__ashrdi3"
    r"|__(u)?cmpdi2|__clzsi2|__ctzsi2|__gnu_thumb1_case_\w+)$"
)


def undefined_symbols(nm: str, lib: Path) -> set[str]:
    """Symbols the archive's objects need that none of its objects defines."""
    out = subprocess.run([nm, str(lib)], check=True, capture_output=True, text=True).stdout
    needed, defined = set(), set()
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in ("U", "w"):
            needed.add(parts[1])
        elif len(parts) == 3:
            defined.add(parts[2])
    return needed - defined


def call_graph(ci_dir: Path) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    edge = re.compile(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"')
    for ci in ci_dir.rglob("*.ci"):
        for src, dst in edge.findall(ci.read_text()):
            edges.setdefault(src.split(":")[-1], set()).add(dst.split(":")[-1])
    return edges


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """Iterative DFS (the checker keeps the rule it enforces)."""
    state: dict[str, int] = {}
    for root in graph:
        if state.get(root):
            continue
        stack = [(root, iter(sorted(graph.get(root, ()))))]
        path = [root]
        state[root] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state.get(child) == 1:
                return [*path[path.index(child):], child]
            elif not state.get(child):
                state[child] = 1
                path.append(child)
                stack.append((child, iter(sorted(graph.get(child, ())))))
    return None


def check_image(nm: str, image: Path) -> int:
    out = subprocess.run([nm, str(image)], check=True, capture_output=True, text=True).stdout
    linked = sorted({line.split()[-1] for line in out.splitlines() if line.split()
                     and FLOAT_HELPER.match(line.split()[-1])})
    for sym in linked:
        print(f"check_core: {image.name}: floating-point helper linked: {sym}", file=sys.stderr)
    if not linked:
        print(f"check_core: {image.name}: no floating-point helper linked")
    return 1 if linked else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nm", default="nm")
    ap.add_argument("--lib", type=Path)
    ap.add_argument("--image", type=Path, help="a linked image: no float helper may be in it")
    ap.add_argument("--ci-dir", type=Path)
    args = ap.parse_args()
    if args.image is not None:
        return check_image(args.nm, args.image)
    if args.lib is None:
        ap.error("--lib or --image")
    errors = []
    for sym in sorted(undefined_symbols(args.nm, args.lib)):
        if FLOAT_HELPER.match(sym):
            errors.append(f"floating-point helper referenced: {sym}")
        elif not ALLOWED.match(sym):
            errors.append(f"the core calls {sym}: it may call nothing of the OS, libc or heap")
    if args.ci_dir is not None:
        graph = call_graph(args.ci_dir)
        if not any(args.ci_dir.rglob("*.ci")):
            errors.append(f"no call-graph files (*.ci) under {args.ci_dir}: build with -fcallgraph-info")
        cycle = find_cycle(graph)
        if cycle:
            errors.append("recursion: " + " -> ".join(cycle))
    for e in errors:
        print(f"check_core: {args.lib.name}: {e}", file=sys.stderr)
    if not errors:
        print(f"check_core: {args.lib.name}: no float, heap, OS calls or recursion")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
