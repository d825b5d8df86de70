"""Fault verdicts and safety-monitor findings as text: for the CLI and report.md."""

from __future__ import annotations


def _check_text(name: str, c: dict) -> str:
    if name == "detected":
        got = "not detected" if c["latency_ms"] is None else f"{c['latency_ms']} ms"
        extra = f" + {c['allowance_ms']} ms" if c.get("allowance_ms") else ""
        return f"{'+'.join(c['flags'])} {got} (limit {c['limit_ms']:g} ms{extra})"
    if name == "reaction":
        bad = "" if c["first_breach_s"] is None else f", breached at {c['first_breach_s']} s"
        return f"{c['reaction']} from {c['from_s']} to {c['to_s']} s{bad}"
    if name == "tolerated":
        return "no flag" if c["first_flag_s"] is None else f"a flag at {c['first_flag_s']} s"
    if name == "plant_torque_zero":
        got = "never" if c["latency_ms"] is None else f"after {c['latency_ms']} ms"
        again = "" if c["torque_again_s"] is None else f", torque again at {c['torque_again_s']} s"
        return f"nodes at zero torque {got} (limit {c['limit_ms']:g} ms){again}"
    if name == "release":
        rel = "never released" if c["released_s"] is None else f"released at {c['released_s']} s"
        drive = "" if c["drive_before_release_s"] is None else f", drive torque before it at {c['drive_before_release_s']} s"
        return rel + drive
    if name == "recovered":
        if "why" in c:
            return c["why"]
        got = "flags stay" if c["latency_ms"] is None else f"clear after {c['latency_ms']} ms"
        return f"{got} from {c['from_s']} s (limit {c['limit_ms']:g} ms)"
    if name == "drive_resumes":
        got = "no drive torque" if c["after_s"] is None else f"after {c['after_s']} s"
        return f"{got} from {c['from_s']} s (limit {c['limit_s']:g} s)"
    return str(c)


def verdict_lines(summary: dict) -> list[str]:
    """One line per fault and check, then the monitor's findings."""
    lines = []
    for v in summary.get("fault_verdicts", []):
        lines.append(f"{'PASS' if v['pass'] else 'FAIL'} {v['fault']} (flags from {v['flag_source']})")
        for name, c in v["checks"].items():
            lines.append(f"  {'ok  ' if c['pass'] else 'FAIL'} {name}: {_check_text(name, c)}")
    lines.append(safety_line(summary))
    return lines


def safety_line(summary: dict) -> str:
    n = summary.get("safety_violations", 0)
    if not n:
        return "safety monitor: no violation"
    by = ", ".join(f"{k} {v}" for k, v in summary.get("safety_violations_by_rule", {}).items())
    return f"safety monitor: {n} violations ({by})"


def markdown(summary: dict) -> list[str]:
    """report.md's sections on faults and the safety monitor."""
    out = ["## Safety monitor (R1-R7, pyhil/rig/safety_monitor.py)", "", safety_line(summary) + ".", ""]
    first = summary.get("safety_first_violations", [])
    if first:
        out += ["First violations:", ""] + [f"- {x}" for x in first] + [""]
    verdicts = summary.get("fault_verdicts")
    if verdicts:
        out += ["## Fault injection", "", "| fault | check | result | detail |", "|---|---|---|---|"]
        for v in verdicts:
            for name, c in v["checks"].items():
                out.append(f"| {v['fault']} | {name} | {'pass' if c['pass'] else '**FAIL**'} | {_check_text(name, c)} |")
        out.append("")
    lost = summary.get("controller_lost")
    if lost:
        out += ["## Controller lost", "",
                f"At {lost['t_s']} s; the actuator nodes zeroed their torque when the last command was "
                f"{lost['plant_torque_zero_after_ms']} ms old (timeout {lost['command_timeout_ms']:g} ms).", ""]
    return out
