"""The main job (demo) reaches every mode; the host program replays it bit for bit."""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

from pyhil.tools.demo import run

REPLAY = Path(__file__).resolve().parent.parent / "build" / "host" / "vcu_replay"


def test_demo_visits_every_mode_and_replay_matches(tmp_path):
    lines: list[str] = []
    inputs, outputs = tmp_path / "in.csv", tmp_path / "out.csv"
    assert run(record=inputs, outputs=outputs, echo=lines.append) == 0
    text = "\n".join(lines)
    for mode in ("EV -> CD", "CD -> CS", "CS -> CD", "CD -> EV"):
        assert f"energy mode {mode}" in text
    r = subprocess.run([str(REPLAY), str(inputs)], capture_output=True, text=True, check=True)
    replayed = list(csv.DictReader(r.stdout.splitlines()))
    expected = list(csv.DictReader(outputs.open()))
    assert len(replayed) == len(expected) == 3610  # 10 key-on steps, then 36 s
    for k, (a, b) in enumerate(zip(replayed, expected, strict=True)):
        assert {f: a[f] for f in b} == b, f"step {k}"


def test_replay_rejects_bad_input(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("not,the,header\n")
    r = subprocess.run([str(REPLAY), str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and "line 1" in r.stderr
    r = subprocess.run([str(REPLAY), str(tmp_path / "missing.csv")], capture_output=True, text=True)
    assert r.returncode == 1 and "cannot open" in r.stderr
