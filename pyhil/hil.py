"""The HIL regression on a SocketCAN interface (`make hil` runs it, natively or in a VM).

    python -m pyhil.hil --iface vcan0 --out results/hil

Checks, each written to hil_checks.json and hil_report.md:
1. lockstep: the scenario closed-loop against the controller program (build/host/vcu)
   on the interface, with unknown-ID, wrong-length and bad-checksum frames injected;
   it must agree with the in-process `sim` run of the same scenario exactly;
2. controller death: the controller is killed (SIGKILL) mid-run; the rig must notice
   it from the process (not from a timeout), stop with a clear error and keep its trace
   and frame log, and its actuator nodes must have zeroed their torque within their
   command timeout. How soon it noticed is measured (noticed_after_ms), not judged: a
   loaded machine may be slow, which is no failure;
3. realtime: the controller on its own clock; its 10 ms period error (p50/p99/max) and
   overruns as it reports them; when the rig stops sending, its commands must go to
   the safe state (no torque) within the RX timeouts;
4. faults: a fault scenario with controller restarts (the vcu process killed and
   started again, once at once and once after 300 ms down) must give the in-process
   `sim` run, and the actuator nodes must zero their torque while it is down.
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import can

from .canrig import CanRigError, ControllerLostError, open_bus, start_controller
from .compare import compare
from .faultspec import FLAG_BITS
from .frames import FrameCodec
from .runner import Loop
from .scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIO = ROOT / "scenarios" / "hil_regression.toml"
FAULT_SCENARIO = ROOT / "scenarios" / "faults" / "controller_restart.toml"
# Fault verdicts read flags: in-process every task, over CAN from VCU_Status (100 ms).
FLAG_DEPENDENT = {"fault_verdicts", "faults_pass"}
COMMAND_CHECKS = ("reaction", "plant_torque_zero", "tolerated", "release", "drive_resumes")
VOLATILE = {"wall_s", "bus", "bus_load_avg_pct", "bus_load_peak_pct", "controller_report", "error_frames"}
CHECKS = ("lockstep", "controller_death", "realtime", "faults")


def garbage(seed: int = 7):
    """Frames a broken node might put on the bus, every 7th step."""
    rng = random.Random(seed)

    def frames(step: int) -> list[tuple[int, bytes]]:
        if step % 7:
            return []
        return [(0x7F0 + rng.randrange(15), bytes(rng.randrange(256) for _ in range(8))),  # unknown ID
                (0x110, bytes(2)),  # DRV_Pedal, wrong length
                (0x200, bytes(rng.randrange(256) for _ in range(6)))]  # TMC_Status, garbage content

    return frames


def check_lockstep(sc, iface: str, out: Path) -> dict:
    sim = Loop(sc, "sim").run(out / "sim").summary
    t0 = time.perf_counter()
    hil = Loop(sc, f"socketcan:{iface}", inject=garbage()).run(out / "lockstep").summary
    wall = time.perf_counter() - t0
    diffs = {k: (sim[k], hil.get(k)) for k in sim if k not in VOLATILE and sim[k] != hil.get(k)}
    table3 = compare(out / "sim", out / "lockstep", samples=4000, seed=1)
    report = hil.get("controller_report", "")
    bad = {k: int(v) for k, v in (x.split("=") for x in report.split() if "=" in x) if k.startswith("rx_")}
    return {
        # Unknown identifiers never reach the core: the socket's filters drop them.
        "pass": not diffs and table3["max_err_mps"] == 0.0 and hil["complete"]
        and bad.get("rx_bad_length", 0) > 0 and bad.get("rx_bad_e2e", 0) > 0,
        "differences_from_sim": diffs,
        "table3_vs_sim": table3,
        "sim_s": hil["sim_s"],
        "lockstep_speed_x": round(hil["sim_s"] / wall, 2),
        "controller_report": report,
        "injected_frames_counted": bad,
        "bus_load_peak_pct": hil["bus_load_peak_pct"],
        "mode_switches": hil["mode_switches"],
    }


DEATH_FROM_S, DEATH_STEP = 25.0, 800  # the cycle from its first stop; 8 s in: pulling away


def check_controller_death(sc, iface: str, out: Path) -> dict:
    loop = Loop(replace(sc, cycle=sc.cycle.starting_at(DEATH_FROM_S)), f"socketcan:{iface}")
    holder: dict = {}

    def killer(step: int) -> list:
        if step == DEATH_STEP:
            holder["t_kill"] = time.monotonic()
            loop.transport.proc.kill()
        return []

    loop.inject = killer
    err, noticed_ms, from_process = "", float("nan"), False
    try:
        loop.run(out / "death")
    except CanRigError as exc:
        err = str(exc)
        from_process = isinstance(exc, ControllerLostError)
        noticed_ms = (exc.t_monotonic - holder["t_kill"]) * 1000.0
    kept = all((out / "death" / f).is_file() and (out / "death" / f).stat().st_size > 0
               for f in ("trace.csv", "frames.log", "summary.json"))
    lost = json.loads((out / "death" / "summary.json").read_text()).get("controller_lost", {}) if kept else {}
    zero_ms = lost.get("plant_torque_zero_after_ms")
    # Pulling away: the nodes had torque to drop, and dropped it within their timeout.
    pulling = (lost.get("tm_trq_Nm_at_loss") or 0.0) > 0.0
    zeroed = zero_ms is not None and zero_ms <= lost["command_timeout_ms"]
    return {"pass": from_process and kept and pulling and zeroed, "error": err,
            "noticed_from_process": from_process, "noticed_after_ms": round(noticed_ms, 1),
            "outputs_kept": kept, "tm_trq_Nm_at_loss": lost.get("tm_trq_Nm_at_loss"),
            "plant_torque_zero_after_ms": zero_ms, "command_timeout_ms": lost.get("command_timeout_ms")}


RELEASED_AT_START_S = 0.5
RELEASE_FLAG = 1 << FLAG_BITS["DRIVER_RELEASE"]


def check_realtime(iface: str, seconds: float = 4.0) -> dict:
    """Controller on its own clock; the rig feeds a healthy 20 km/h drive (the machines
    report the torque commanded), then goes silent; the controller must fall back to
    the safe state."""
    proc = start_controller(iface, "realtime")
    codec = FrameCodec()
    rig = open_bus("socketcan", iface, 500_000)
    seen: list[dict] = []  # decoded controller commands, with "t" since the start
    try:
        frames = {
            "DRV_Pedal": {"acc_pedal_pml": 20.0}, "CHS_Speed": {"veh_spd_c01kmh": 20.0},
            "TMC_Status": {"tm_spd_rpm": 609}, "TMC_Limits": {"tm_trq_mot_max_dNm": 1300, "tm_trq_gen_max_dNm": 1300},
            "ISG_Status": {}, "ISG_Limits": {"isg_trq_mot_max_dNm": 600, "isg_trq_gen_max_dNm": 600},
            "ECU_Status": {}, "BMS_Status": {"soc_c01pct": 50.0, "pack_v_dV": 330},
            "BMS_Limits": {"p_dis_max_hW": 100, "p_chg_max_hW": 60},
        }
        status_flags = 0
        t_start = time.monotonic()
        t_next = t_start
        t_silent = t_start + seconds
        while time.monotonic() < t_silent + 1.0:
            now = time.monotonic()
            if now < t_silent and now >= t_next:
                # The driver's foot is off the accelerator for the first 0.5 s, and when the
                # controller asks for it (DRIVER_RELEASE in VCU_Status): after its start or a
                # lost source it drives only once it has seen it released (R4).
                lift = now - t_start < RELEASED_AT_START_S or status_flags & RELEASE_FLAG
                frames["DRV_Pedal"]["acc_pedal_pml"] = 0.0 if lift else 20.0
                for name, sig in frames.items():
                    fid, data = codec.encode(name, sig)
                    rig.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                t_next += 0.01
            msg = rig.recv(timeout=0.002)
            if msg is not None and msg.arbitration_id == 0x300:
                status_flags = int(codec.decode(0x300, bytes(msg.data))["fault_flags"])
            if msg is not None and msg.arbitration_id in (0x100, 0x101):
                d = codec.decode(msg.arbitration_id, bytes(msg.data))
                seen.append({"t": time.monotonic() - t_start, **d})
                if msg.arbitration_id == 0x100:
                    # Ideal machines: they report the torque last commanded (the
                    # controller's torque monitoring compares the two).
                    frames["TMC_Status"]["tm_trq_act_dNm"] = d["tm_trq_req_dNm"]
                    frames["ISG_Status"]["isg_trq_act_dNm"] = d["isg_trq_req_dNm"]
                    frames["ECU_Status"]["eng_trq_act_dNm"] = d["eng_trq_req_dNm"]
    finally:
        proc.send_signal(signal.SIGTERM)
        _, report = proc.communicate(timeout=10.0)
        rig.shutdown()
    report = report.decode(errors="replace").strip()
    stats = {k: int(v) for k, v in (x.split("=") for x in report.split() if "=" in x)}
    driving = [d for d in seen if "tm_trq_req_dNm" in d and 1.0 < d["t"] < seconds - 0.2]
    after = [d for d in seen if d["t"] > seconds + 0.3]
    torque_while_driving = any(d["tm_trq_req_dNm"] > 0 for d in driving)
    safe_after = bool(after) and all(
        d.get("tm_trq_req_dNm", 0) == 0 and d.get("eng_trq_req_dNm", 0) == 0 for d in after if "tm_trq_req_dNm" in d
    ) and any(d.get("work_mode") == 0 for d in after if "work_mode" in d)
    return {
        "pass": torque_while_driving and safe_after and "stopped by SIGTERM" in report,
        "drove_with_torque": torque_while_driving,
        "safe_after_rig_silent": safe_after,
        "period_err_p50_us": stats.get("period_err_p50_us"),
        "period_err_p99_us": stats.get("period_err_p99_us"),
        "period_err_max_us": stats.get("period_err_max_us"),
        "overruns": stats.get("overruns"),
        "steps": stats.get("steps"),
        "controller_report": report,
    }


def check_faults(bus: str, out: Path, path: Path = FAULT_SCENARIO, seconds: float = 25.0) -> dict:
    """`bus`: socketcan:IFACE here (the tests use virtual:NAME). The first `seconds` of
    the scenario: both restarts and the recovery after the first."""
    sc = load_scenario(path)
    sc = replace(sc, cycle=sc.cycle.first(seconds))
    sim = Loop(sc, "sim").run(out / "faults_sim").summary
    hil = Loop(sc, bus).run(out / "faults").summary
    diffs = {k: (sim[k], hil.get(k)) for k in sim
             if k not in VOLATILE | FLAG_DEPENDENT and sim[k] != hil.get(k)}
    same_checks = all(vh["checks"].get(c) == vs["checks"].get(c)
                      for vs, vh in zip(sim["fault_verdicts"], hil["fault_verdicts"], strict=True)
                      for c in COMMAND_CHECKS)
    zeroed = [v["checks"]["plant_torque_zero"] for v in hil["fault_verdicts"] if "plant_torque_zero" in v["checks"]]
    return {"pass": hil["complete"] and not diffs and same_checks and bool(zeroed) and all(z["pass"] for z in zeroed),
            "scenario": sc.name, "differences_from_sim": diffs, "command_checks_as_in_sim": same_checks,
            "plant_torque_zero": zeroed, "fault_verdicts": hil["fault_verdicts"],
            "safety_violations_by_rule": hil["safety_violations_by_rule"]}


def write_report(out: Path, checks: dict) -> Path:
    lines = ["# HIL regression (SocketCAN)", "", f"Interface: {checks['iface']}; scenario: {checks['scenario']}", ""]
    for name in CHECKS:
        c = checks[name]
        lines += [f"## {name}: {'PASS' if c['pass'] else 'FAIL'}", "", "```", json.dumps(c, indent=2), "```", ""]
    lines += ["Plots and the lockstep run's report: lockstep/report.md (from `pyhil run`)."]
    path = out / "hil_report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iface", default="vcan0")
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "hil")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        sc = load_scenario(args.scenario)
        checks = {"iface": args.iface, "scenario": sc.name}
        print(f"hil: lockstep regression on {args.iface} ({sc.cycle.duration_s:.0f} simulated s) ...", flush=True)
        checks["lockstep"] = check_lockstep(sc, args.iface, args.out)
        print("hil: controller death ...", flush=True)
        checks["controller_death"] = check_controller_death(sc, args.iface, args.out)
        print("hil: realtime clock ...", flush=True)
        checks["realtime"] = check_realtime(args.iface)
        print(f"hil: fault scenario {FAULT_SCENARIO.name} (controller restarts) ...", flush=True)
        checks["faults"] = check_faults(f"socketcan:{args.iface}", args.out)
    except (CanRigError, OSError, ValueError, subprocess.SubprocessError) as exc:
        print(f"hil: error: {exc}", file=sys.stderr)
        return 2
    (args.out / "hil_checks.json").write_text(json.dumps(checks, indent=2) + "\n")
    try:
        from .report import write_report as run_report

        run_report(args.out / "lockstep")
    except (OSError, ValueError) as exc:
        print(f"hil: report: {exc}", file=sys.stderr)
    report = write_report(args.out, checks)
    ok = all(checks[k]["pass"] for k in CHECKS)
    ls, rt = checks["lockstep"], checks["realtime"]
    print(f"hil: lockstep {'PASS' if ls['pass'] else 'FAIL'} ({ls['lockstep_speed_x']}x real time, "
          f"max velocity difference to sim {ls['table3_vs_sim']['max_err_mps']:.4f} m/s); "
          f"controller death {'PASS' if checks['controller_death']['pass'] else 'FAIL'} "
          f"(noticed after {checks['controller_death']['noticed_after_ms']} ms, torque zero after "
          f"{checks['controller_death']['plant_torque_zero_after_ms']} ms); "
          f"realtime {'PASS' if rt['pass'] else 'FAIL'} (period error p50 {rt['period_err_p50_us']} us, "
          f"p99 {rt['period_err_p99_us']} us, max {rt['period_err_max_us']} us, overruns {rt['overruns']}); "
          f"faults {'PASS' if checks['faults']['pass'] else 'FAIL'}")
    print(f"hil: report {report}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
