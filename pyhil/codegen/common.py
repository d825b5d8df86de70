"""Shared by the generators: write the outputs, or check the committed ones are current."""

from __future__ import annotations

import sys
from pathlib import Path


def write_or_check(files: dict[Path, str], check: bool) -> int:
    stale = [p for p, text in files.items() if not p.is_file() or p.read_text() != text]
    if check:
        for p in stale:
            print(f"stale: {p} differs from its generator's output; run `make gen`", file=sys.stderr)
        return 1 if stale else 0
    for p in stale:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(files[p])
        print(f"wrote {p}")
    return 0
