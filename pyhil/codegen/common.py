"""Shared by the generators: write the outputs, or check the committed ones are current."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger("pyhil.codegen")


def setup_logging() -> None:
    """A generator run as a program: its diagnostics on stderr, one line each."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")


def write_or_check(files: dict[Path, str], check: bool) -> int:
    stale = [p for p, text in files.items() if not p.is_file() or p.read_text() != text]
    if check:
        for p in stale:
            log.error("stale: %s differs from its generator's output; run `make gen`", p)
        return 1 if stale else 0
    for p in stale:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(files[p])
        log.info("wrote %s", p)
    return 0
