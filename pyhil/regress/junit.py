"""JUnit XML for CI systems (Jenkins, GitLab, GitHub): one test suite per scenario, one
test case per criterion; a failed criterion is a <failure>, a criterion that does not
apply (bus load on the ideal bus) is <skipped>, a scenario that could not run an <error>."""

from __future__ import annotations

import re
import socket
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from .results import ScenarioResult

# XML 1.0 has no place for these; a controller's stderr (colour codes) may carry them.
_ILLEGAL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f]")


def _text(s: str) -> str:
    return _ILLEGAL.sub(lambda m: f"\\x{ord(m.group()):02x}", s)


def write_junit(path: Path, suite_name: str, results: Sequence[ScenarioResult]) -> None:
    host = socket.gethostname() or "localhost"
    root = ET.Element("testsuites", name=suite_name)
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    for r in results:
        ts = ET.SubElement(root, "testsuite", name=f"{suite_name}.{r.name}", timestamp=r.started,
                           hostname=host, time=f"{r.wall_s:.3f}")
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        props = ET.SubElement(ts, "properties")
        for k, v in (("scenario_file", str(r.path)), ("bus", r.bus), ("out_dir", str(r.out_dir))):
            ET.SubElement(props, "property", name=k, value=v)
        if r.error is not None:
            case = ET.SubElement(ts, "testcase", classname=f"{suite_name}.{r.name}", name="run", time="0")
            ET.SubElement(case, "error", message=_text(r.error)).text = _text(r.error)
            counts["tests"] += 1
            counts["errors"] += 1
        for v in r.verdicts:
            case = ET.SubElement(ts, "testcase", classname=f"{suite_name}.{r.name}", name=v.name, time="0")
            counts["tests"] += 1
            if v.status == "fail":
                ET.SubElement(case, "failure", message=_text(v.detail), type="criterion").text = _text(v.detail)
                counts["failures"] += 1
            elif v.status == "skip":
                ET.SubElement(case, "skipped", message=_text(v.detail))
                counts["skipped"] += 1
            else:
                ET.SubElement(case, "system-out").text = _text(v.detail)
        for k, n in counts.items():
            ts.set(k, str(n))
            totals[k] += n
    for k, n in totals.items():
        root.set(k, str(n))
    ET.indent(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
