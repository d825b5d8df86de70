"""Argument types shared by the command line and the tools' subcommands: a bad value
is argparse's usage error (exit 2, one line), never a traceback later."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def output_dir(text: str) -> Path:
    """An output folder: created if missing; an existing file of that name is refused
    before anything runs (it failed deep in a run as FileExistsError)."""
    path = Path(text)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise argparse.ArgumentTypeError(f"{p} exists and is not a folder: give a folder for the results")
            # Nothing is made before the run: a folder that could not be failed at its end.
            if not os.access(p, os.W_OK | os.X_OK):
                raise argparse.ArgumentTypeError(
                    f"{p} is not writable (read-only or not yours): give a folder for the results you can write"
                )
            break
    return path
