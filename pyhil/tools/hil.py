"""The HIL regression on a SocketCAN interface (`make hil` runs it, natively or in a VM).

    pyhil hil --iface vcan0 --out results/hil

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
   `sim` run, and the actuator nodes must zero their torque while it is down;
5. port: the Linux port's defences on the socket: a flood of bad frames (cangen, or a
   Python raw socket) must not stop the 10 ms task, every frame lost at the socket
   must appear in rx_overflow, and after SIGTERM the last PtCmd and AuxCmd on the bus
   are the safe ones; as root also on a vcan of its own: down at start -> exit 3, down
   while running -> errors counted at little CPU and resumed, removed -> exit 4.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import os
import random
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import can

from pyhil.argtypes import output_dir
from pyhil.can.codec import FrameCodec
from pyhil.can.e2e import frame_checksum
from pyhil.can.transport import CanRigError, ControllerLostError, open_bus, start_controller, vcu_program
from pyhil.errors import UserError
from pyhil.report.compare import compare
from pyhil.resources import checkout
from pyhil.rig.faultspec import FLAG_BITS
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario

log = logging.getLogger(__name__)

# Relative to the checkout (pyhil.resources.checkout).
DEFAULT_SCENARIO = Path("scenarios") / "hil_regression.toml"
FAULT_SCENARIO = Path("scenarios") / "faults" / "controller_restart.toml"
# Fault verdicts read flags: in-process every task, over CAN from VCU_Status (100 ms).
FLAG_DEPENDENT = {"fault_verdicts", "faults_pass"}
COMMAND_CHECKS = ("reaction", "plant_torque_zero", "tolerated", "release", "drive_resumes")
VOLATILE = {"wall_s", "bus", "files", "bus_load_avg_pct", "bus_load_peak_pct", "controller_report", "error_frames"}
CHECKS = ("lockstep", "controller_death", "realtime", "faults", "port")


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
        sent_at: list[float] = []  # the rig's own send times: a starved rig explains a failure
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
                sent_at.append(now)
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
    stopped = "stopped by SIGTERM" in report
    gap_ms = round(1000.0 * max((b - a for a, b in itertools.pairwise(sent_at)), default=0.0), 1)
    why = []
    if not torque_while_driving:
        why.append(f"no drive torque seen between 1.0 s and {seconds - 0.2:g} s"
                   + (f" (the rig itself sent late: up to {gap_ms} ms between its 10 ms bursts, so the"
                      " controller saw its inputs time out; a loaded machine)" if gap_ms > 50 else ""))
    if not safe_after:
        why.append("commands not all zero with work mode 0 after the rig fell silent")
    if not stopped:
        why.append("the controller did not report a clean stop on SIGTERM")
    return {
        "pass": not why,
        "why": "; ".join(why),
        "rig_send_gap_max_ms": gap_ms,
        "drove_with_torque": torque_while_driving,
        "safe_after_rig_silent": safe_after,
        "period_err_p50_us": stats.get("period_err_p50_us"),
        "period_err_p99_us": stats.get("period_err_p99_us"),
        "period_err_max_us": stats.get("period_err_max_us"),
        "overruns": stats.get("overruns"),
        "steps": stats.get("steps"),
        "controller_report": report,
    }


def check_faults(bus: str, out: Path, path: Path | None = None, seconds: float = 25.0) -> dict:
    """`bus`: socketcan:IFACE here (the tests use virtual:NAME). The first `seconds` of
    the scenario: both restarts and the recovery after the first. `path`: default the
    checkout's FAULT_SCENARIO."""
    sc = load_scenario(path or checkout() / FAULT_SCENARIO)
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


# --- the Linux port on a real socket (check "port") ----------------------------------

_CAN_FRAME = struct.Struct("=IB3x8s")
_PTCMD, _AUXCMD = 0x100, 0x101


def _raw_can(iface: str, ids: tuple[int, ...] | None = None) -> socket.socket:
    """A plain SocketCAN socket: python-can costs about 0.5 ms a frame in the VM, this
    a few tens of microseconds, so the rig's side keeps up with the controller."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    if ids is not None:
        mask = 0x7FF | socket.CAN_EFF_FLAG | socket.CAN_RTR_FLAG
        s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, b"".join(struct.pack("=II", i, mask) for i in ids))
    s.bind((iface,))
    s.setblocking(False)
    return s


def _drain(sock: socket.socket, seen: list) -> None:
    for _ in range(100_000):
        try:
            fid, dlc, data = _CAN_FRAME.unpack(sock.recv(_CAN_FRAME.size))
        except BlockingIOError:
            return
        except OSError:  # the link went down: the kernel reports it once
            continue
        seen.append((time.monotonic(), fid & 0x7FF, data[:dlc]))


def _report_stats(report: str) -> dict:
    return {k: int(v) for k, v in (x.split("=") for x in report.split() if "=" in x)}


def _tx_packets(iface: str) -> int:
    return int(Path(f"/sys/class/net/{iface}/statistics/tx_packets").read_text())


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _flooder(iface: str, seconds: float, cangen: bool) -> tuple[subprocess.Popen, str]:
    """Bad DRV_Pedal frames (ID 0x110, 5 random bytes) as fast as they go: cangen if
    can-utils is there, else a Python loop on a raw socket."""
    if cangen and shutil.which("cangen"):
        return subprocess.Popen(["cangen", iface, "-g", "0", "-I", "110", "-L", "5", "-p", "10", "-n",
                                 "100000000"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), "cangen"
    code = ("import os,socket,struct,time\n"
            f"s=socket.socket(socket.AF_CAN,socket.SOCK_RAW,socket.CAN_RAW); s.bind(({iface!r},))\n"
            f"end=time.monotonic()+{seconds}\n"
            "while time.monotonic()<end:\n"
            "    try: s.send(struct.pack('=IB3x8s',0x110,5,os.urandom(8)))\n"
            "    except OSError: time.sleep(0.0005)\n")
    return subprocess.Popen([sys.executable, "-c", code]), "python raw socket"


def _port_flood_and_stop(iface: str, program: Path, flood_s: float, cangen: bool = True) -> dict:
    """Realtime controller at standstill with the brake held (work mode PURE_ELECTRIC,
    friction brake on), a flood of bad frames, healthy again, then SIGTERM while the
    rig still drives. The task must keep its period through the flood (PtCmd frames
    counted), every frame lost at the socket must be in rx_overflow (frames put on the
    interface, from its tx_packets, against those the controller read), and the last
    PtCmd and AuxCmd on the bus must be the safe ones, sealed and in sequence."""
    codec = FrameCodec()
    healthy = {
        "DRV_Pedal": {"brk_pedal_pml": 30.0}, "CHS_Speed": {}, "TMC_Status": {},
        "TMC_Limits": {"tm_trq_mot_max_dNm": 1300, "tm_trq_gen_max_dNm": 1300}, "ISG_Status": {},
        "ISG_Limits": {"isg_trq_mot_max_dNm": 600, "isg_trq_gen_max_dNm": 600}, "ECU_Status": {},
        "BMS_Status": {"soc_c01pct": 50.0, "pack_v_dV": 330}, "BMS_Limits": {"p_dis_max_hW": 100, "p_chg_max_hW": 60},
    }
    obs = _raw_can(iface, (_PTCMD, _AUXCMD))
    feed = _raw_can(iface, ())  # sends only
    seen: list = []
    tx0 = _tx_packets(iface)  # nothing but the controller sends until it is up
    proc = subprocess.Popen([str(program), "--iface", iface, "--clock", "realtime", "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    flood = None
    try:
        t_up = time.monotonic() + 5.0
        while not seen and time.monotonic() < t_up and proc.poll() is None:
            time.sleep(0.005)
            _drain(obs, seen)
        if not seen:
            raise CanRigError(f"port check: no command from {program} within 5 s")
        t0 = time.monotonic()
        t_flood, t_calm, t_stop = t0 + 0.5, t0 + 0.5 + flood_s, t0 + 1.2 + flood_s
        t_next, flooder = t0, ""
        while time.monotonic() < t_stop:
            now = time.monotonic()
            if flood is None and now >= t_flood:
                flood, flooder = _flooder(iface, flood_s, cangen)
            if flood is not None and now >= t_calm and flood.poll() is None:
                flood.terminate()
                flood.wait(5.0)
            if now >= t_next:
                for name, sig in healthy.items():
                    fid, data = codec.encode(name, sig)
                    with contextlib.suppress(OSError):  # ENOBUFS under the flood: not on the bus
                        feed.send(_CAN_FRAME.pack(fid, len(data), data.ljust(8, b"\0")))
                t_next = max(t_next + 0.01, now - 0.02)
            _drain(obs, seen)
            time.sleep(0.002)
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
            flood.wait(5.0)
        proc.send_signal(signal.SIGTERM)
        _, report = proc.communicate(timeout=10.0)
        time.sleep(0.05)
        _drain(obs, seen)
        obs.close()
        feed.close()
    report = report.strip()
    st = _report_stats(report)
    offered = _tx_packets(iface) - tx0 - st.get("tx_frames", 0)  # frames others put on the bus
    lost = offered - st.get("rx_frames", 0)
    pt = [(t, d) for t, i, d in seen if i == _PTCMD]
    aux = [(t, d) for t, i, d in seen if i == _AUXCMD]

    def rate(a: float, b: float) -> float:  # PtCmd frames per 10 ms period in [a, b]
        return round(sum(1 for t, _ in pt if a <= t <= b) / ((b - a) / 0.01), 3)

    rates = {"before": rate(t0 + 0.1, t_flood), "flood": rate(t_flood + 0.1, t_calm),
             "after": rate(t_calm + 0.1, t_stop)}
    # Against the calm phases: the emulated guest on a loaded host misses periods of its
    # own, flood or not (calm rates of 0.48-0.98 were seen), so this only guards against
    # starvation; tests/test_vcu_program.py checks the budget itself, deterministically.
    period_kept = rates["flood"] >= 0.5 * max(rates["before"], rates["after"])
    # The flood must have been more than the budget takes (cangen always is in the VM;
    # a Python flooder there is not), and then every lost frame must be counted.
    flood_effective = st.get("rx_deferred", 0) > 0 and lost > 0
    overflow_counted = abs(st.get("rx_overflow", 0) - lost) <= 30 + lost // 100
    flood_ok = (period_kept and overflow_counted) if flood_effective else flooder != "cangen"
    last_pt, last_aux, prev_aux = (codec.decode(_PTCMD, pt[-1][1]), codec.decode(_AUXCMD, aux[-1][1]),
                                   codec.decode(_AUXCMD, aux[-2][1]))
    sealed = all(d[-1] == frame_checksum(fid, d) for fid, frames in ((_PTCMD, pt[-2:]), (_AUXCMD, aux[-2:]))
                 for _, d in frames)
    in_sequence = all(((fr[-1][1][-2] >> 4) - (fr[-2][1][-2] >> 4)) % 16 == 1 for fr in (pt, aux))
    # One PtCmd and one AuxCmd per task, and one more of each: the stop commands.
    stop_frames = len(pt) == len(aux) == st.get("steps", -2) + 1
    recovered = any(codec.decode(_AUXCMD, d)["work_mode"] != 0 for t, d in aux[:-1] if t > t_calm + 0.1)
    safe_pt = all(last_pt[k] == 0 for k in ("tm_trq_req_dNm", "isg_trq_req_dNm", "eng_trq_req_dNm", "eng_on_req",
                                            "clutch_req"))
    safe_aux = (last_aux["work_mode"] == 0 and last_aux["eng_spd_req_rpm"] == 0
                and last_aux["energy_mode"] == prev_aux["energy_mode"]
                and last_aux["brk_fric_req_daNm"] == prev_aux["brk_fric_req_daNm"] > 0)
    return {
        "pass": flood_ok and stop_frames and recovered and sealed and in_sequence and safe_pt and safe_aux
        and "stopped by SIGTERM" in report,
        "flood_effective": flood_effective if flood_effective or flooder == "cangen" else
        "no: the Python flooder did not exceed the receive budget (install can-utils for cangen)",
        "flooder": flooder,
        "flood_s": flood_s,
        "frames_offered": offered,
        "frames_read": st.get("rx_frames"),
        "frames_lost": lost,
        "rx_overflow": st.get("rx_overflow"),
        "rx_deferred_ticks": st.get("rx_deferred"),
        "rx_bad_e2e": st.get("rx_bad_e2e"),
        "ptcmd_per_10ms": rates,
        "steps": st.get("steps"),
        "overruns": st.get("overruns"),
        "last_ptcmd": last_pt,
        "last_auxcmd": last_aux,
        "auxcmd_before": prev_aux,
        "driving_again_after_flood": recovered,
        "stop_frames_after_last_task": stop_frames,
        "stop_frames_sealed_in_sequence": sealed and in_sequence,
        "controller_report": report,
    }


def _port_link_down_and_removed(iface: str, program: Path) -> dict:
    """A dedicated vcan (root only): down at start -> exit 3; down while running ->
    the loop counts errors, keeps its 10 ms task and little CPU, and resumes when the
    link is back; removed while running -> exit 4."""
    def ip(*args: str) -> None:
        subprocess.run(["ip", "link", *args], check=True, capture_output=True)

    ip("add", iface, "type", "vcan")
    try:
        try:
            r = subprocess.run([str(program), "--iface", iface, "--clock", "realtime"], capture_output=True,
                               text=True, timeout=3.0)
            down_at_start = {"exit": r.returncode, "message": r.stderr.strip()}
        except subprocess.TimeoutExpired:
            down_at_start = {"exit": None, "message": "still running after 3 s (not detected)"}
        ip("set", "up", iface)
        obs = _raw_can(iface, (_PTCMD,))
        proc = subprocess.Popen([str(program), "--iface", iface, "--clock", "realtime", "--quiet"],
                                stderr=subprocess.PIPE, text=True)
        seen: list = []
        time.sleep(0.2)
        cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
        time.sleep(0.5)
        cpu_up_pct = 100.0 * (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - t0)
        ip("set", "down", iface)
        cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
        time.sleep(0.6)
        cpu_pct = 100.0 * (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - t0)
        _drain(obs, [])
        ip("set", "up", iface)
        t_up = time.monotonic()
        time.sleep(0.5)
        _drain(obs, seen)
        resumed = sum(1 for t, _, _ in seen if t > t_up)
        obs.close()
        alive_while_down = proc.poll() is None
        ip("del", iface)
        t_del = time.monotonic()
        try:
            _, report = proc.communicate(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, report = proc.communicate()
        exit_after_ms = (time.monotonic() - t_del) * 1000.0
    finally:
        subprocess.run(["ip", "link", "del", iface], capture_output=True)
    st = _report_stats(report)
    return {
        "pass": down_at_start["exit"] == 3 and f"ip link set up {iface}" in down_at_start["message"]
        and alive_while_down and cpu_pct < 50.0 and resumed >= 25 and st.get("tx_errors", 0) > 0
        and proc.returncode == 4,
        "down_at_start": down_at_start,
        # A busy retry loop would hold a CPU at about 100 %; the 10 ms task alone costs
        # a few % in the emulated guest (up to about 20 % on a loaded host).
        "cpu_pct_while_up": round(cpu_up_pct, 1),
        "cpu_pct_while_down": round(cpu_pct, 1),
        "ptcmd_in_0.5s_after_up": resumed,
        "exit_when_removed": proc.returncode,
        "exit_after_ms": round(exit_after_ms, 1),
        "controller_report": report.strip(),
    }


def check_port(iface: str, program: Path | None = None, flood_s: float = 1.0) -> dict:
    """The Linux port's own defences on a real socket (issue 8: receive budget,
    SO_RXQ_OVFL, IFF_UP, stop commands, socket errors). `program`: default the host
    build's vcu."""
    program = program or vcu_program()
    out: dict = {}
    try:
        out["flood_and_stop"] = _port_flood_and_stop(iface, program, flood_s)
    except (OSError, IndexError, KeyError, subprocess.SubprocessError, CanRigError) as exc:
        out["flood_and_stop"] = {"pass": False, "error": repr(exc)}
    if os.geteuid() == 0 and subprocess.run(["modprobe", "vcan"], capture_output=True).returncode == 0:
        try:
            out["link"] = _port_link_down_and_removed("vcanport0", program)
        except (OSError, subprocess.SubprocessError) as exc:
            out["link"] = {"pass": False, "error": repr(exc)}
    else:
        out["link"] = {"pass": True, "skipped": "needs root to make and break an interface"}
    out["pass"] = out["flood_and_stop"]["pass"] and out["link"]["pass"]
    return out


def write_report(out: Path, checks: dict) -> Path:
    lines = ["# HIL regression (SocketCAN)", "", f"Interface: {checks['iface']}; scenario: {checks['scenario']}", ""]
    for name in CHECKS:
        c = checks[name]
        lines += [f"## {name}: {'PASS' if c['pass'] else 'FAIL'}", "", "```", json.dumps(c, indent=2), "```", ""]
    lines += ["Plots and the lockstep run's report: lockstep/report.md (from `pyhil run`)."]
    path = out / "hil_report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """`pyhil hil`'s options."""
    ap.add_argument("--iface", default="vcan0", help="the SocketCAN interface (default vcan0)")
    ap.add_argument("--scenario", type=Path, help="the lockstep scenario (default: the checkout's "
                    f"{DEFAULT_SCENARIO})")
    ap.add_argument("--out", type=output_dir, help="report directory (default: the checkout's results/hil)")


def run(args: argparse.Namespace) -> int:
    """`pyhil hil` (make hil): 0 when every check passes, 1 when one fails."""
    root = checkout()
    out = args.out or root / "results" / "hil"
    scenario = args.scenario or root / DEFAULT_SCENARIO
    out.mkdir(parents=True, exist_ok=True)
    try:
        sc = load_scenario(scenario)
        checks = {"iface": args.iface, "scenario": sc.name}
        log.info("lockstep regression on %s (%.0f simulated s) ...", args.iface, sc.cycle.duration_s)
        checks["lockstep"] = check_lockstep(sc, args.iface, out)
        log.info("controller death ...")
        checks["controller_death"] = check_controller_death(sc, args.iface, out)
        log.info("realtime clock ...")
        checks["realtime"] = check_realtime(args.iface)
        log.info("fault scenario %s (controller restarts) ...", FAULT_SCENARIO.name)
        checks["faults"] = check_faults(f"socketcan:{args.iface}", out)
        log.info("the port on a real socket (flood, stop commands, link down) ...")
        checks["port"] = check_port(args.iface)
    except (OSError, subprocess.SubprocessError) as exc:
        # The regression drives sockets, processes and interfaces: their failures are
        # the environment's (no vcan, no permission), reported as such.
        raise UserError(f"hil: {exc}") from exc
    (out / "hil_checks.json").write_text(json.dumps(checks, indent=2) + "\n")
    try:
        from pyhil.report.run import write_report as run_report

        run_report(out / "lockstep")
    except UserError as exc:
        log.warning("report: %s", exc)
    report = write_report(out, checks)
    ok = all(checks[k]["pass"] for k in CHECKS)
    ls, rt, pf = checks["lockstep"], checks["realtime"], checks["port"]["flood_and_stop"]
    print(f"hil: lockstep {'PASS' if ls['pass'] else 'FAIL'} ({ls['lockstep_speed_x']}x real time, "
          f"max velocity difference to sim {ls['table3_vs_sim']['max_err_mps']:.4f} m/s); "
          f"controller death {'PASS' if checks['controller_death']['pass'] else 'FAIL'} "
          f"(noticed after {checks['controller_death']['noticed_after_ms']} ms, torque zero after "
          f"{checks['controller_death']['plant_torque_zero_after_ms']} ms); "
          f"realtime {'PASS' if rt['pass'] else 'FAIL: ' + rt['why']} (period error p50 {rt['period_err_p50_us']} us, "
          f"p99 {rt['period_err_p99_us']} us, max {rt['period_err_max_us']} us, overruns {rt['overruns']}); "
          f"faults {'PASS' if checks['faults']['pass'] else 'FAIL'}; "
          f"port {'PASS' if checks['port']['pass'] else 'FAIL'} (PtCmd per 10 ms {pf.get('ptcmd_per_10ms')}, "
          f"{pf.get('frames_lost')} frames lost, rx_overflow {pf.get('rx_overflow')}; "
          f"last AuxCmd work mode {pf.get('last_auxcmd', {}).get('work_mode')})")
    print(f"hil: report {report}")
    return 0 if ok else 1
