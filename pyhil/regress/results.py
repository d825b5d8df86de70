"""What a regression run of one scenario leaves: its verdicts and where its files are."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pyhil.rig.expect import Verdict


@dataclass
class ScenarioResult:
    name: str
    path: Path
    bus: str
    out_dir: Path
    started: str  # ISO time, for JUnit
    wall_s: float = 0.0
    error: str | None = None  # the scenario could not run (a bus error, a dead controller)
    verdicts: list[Verdict] = field(default_factory=list)
    plots: list[tuple[str, Path]] = field(default_factory=list)  # (title, PNG)
    baseline_written: Path | None = None

    @property
    def ok(self) -> bool:
        return self.error is None and all(v.ok for v in self.verdicts)

    @property
    def failures(self) -> list[Verdict]:
        return [v for v in self.verdicts if v.status == "fail"]
