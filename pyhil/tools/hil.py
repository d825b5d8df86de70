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
import math
import os
import random
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from pyhil.argtypes import output_dir
from pyhil.can.codec import FrameCodec
from pyhil.can.e2e import frame_checksum
from pyhil.can.transport import CanRigError, ControllerLostError, start_controller, vcu_program
from pyhil.errors import UserError
from pyhil.report.compare import compare
from pyhil.resources import checkout
from pyhil.rig.faultspec import FLAG_BITS
from pyhil.rig.runner import Loop
from pyhil.rig.scenario import load_scenario
from pyhil.tools.hil_verdict import (
    FAIL,
    INCONCLUSIVE,
    PASS,
    SKIPPED,
    MachineLog,
    controller_windows,
    explained_overruns,
    hogged,
    intersect,
    longest,
    machine_lost_s,
    on_time_windows,
    overall,
    verdict,
    worst,
)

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


# --- raw SocketCAN, for the checks on the wall clock (realtime, port) ------------------

_CAN_FRAME = struct.Struct("=IB3x8s")
_PTCMD, _AUXCMD, _VCU_STATUS = 0x100, 0x101, 0x300


# asm-generic/socket.h; Python's socket module does not export them
_SO_TIMESTAMPNS, _SO_RCVBUFFORCE, _SO_RXQ_OVFL = 35, 33, 40
_TIMESPEC = struct.Struct("=qq")
_U32 = struct.Struct("=I")
# The observers' receive buffer: a rig held off the CPU for seconds (seen in the loaded
# VM) must not lose the controller's frames it counts; about 4000 frames.
OBS_RCVBUF = 4 << 20


def _raw_can(iface: str, ids: tuple[int, ...] | None = None) -> socket.socket:
    """A plain SocketCAN socket: python-can costs about 0.5 ms a frame in the VM, this
    a few tens of microseconds, so the rig's side keeps up with the controller. Frames
    received carry the kernel's receive time (SO_TIMESTAMPNS) and the socket's count
    of frames it dropped for a full queue (SO_RXQ_OVFL), see _drain. An observer (ids
    given) gets a receive buffer of OBS_RCVBUF where it may (root; else the system's
    maximum)."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    if ids is not None:
        mask = 0x7FF | socket.CAN_EFF_FLAG | socket.CAN_RTR_FLAG
        s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, b"".join(struct.pack("=II", i, mask) for i in ids))
        try:
            s.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, OBS_RCVBUF)
        except OSError:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, OBS_RCVBUF)
    s.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    s.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
    s.bind((iface,))
    s.setblocking(False)
    return s


def _realtime_to_monotonic(tries: int = 5) -> float:
    """time.monotonic() - time.time(), from the pair of readings least far apart: a
    rig preempted between the two would shift every stamp of a drain by as long (a
    10 ms shift makes a gap of the controller's frames where there was none)."""
    best = (math.inf, 0.0)
    for _ in range(tries):
        m1 = time.monotonic()
        r = time.time()
        m2 = time.monotonic()
        best = min(best, (m2 - m1, (m1 + m2) / 2 - r))
    return best[1]


# A kernel stamp this far before its reading is not believed (see _drain).
STAMP_MAX_AGE_S = 2.0


def _drain(sock: socket.socket, seen: list, counts: dict[str, int] | None = None) -> None:
    """Append (time, identifier, payload) for each frame waiting. The time is when the
    kernel received it, on time.monotonic()'s scale: a rig held off the CPU reads its
    frames late, but their times stay those of the bus, so rates and gaps measure the
    controller, not the rig. The stamps are CLOCK_REALTIME, which may be stepped (NTP)
    between a frame and its reading: a stamp in the future or more than STAMP_MAX_AGE_S
    old is replaced by the reading time. `counts` gets "replaced" (added to) and
    "dropped" (the frames this socket lost for a full queue, so far)."""
    counts = {} if counts is None else counts
    to_monotonic = _realtime_to_monotonic()
    ancillary = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_U32.size)
    while True:
        try:
            raw, anc, _, _ = sock.recvmsg(_CAN_FRAME.size, ancillary)
        except BlockingIOError:
            return
        except OSError:  # the link went down: the kernel reports it once; read on next time
            return
        fid, dlc, data = _CAN_FRAME.unpack(raw)
        t = None
        for level, kind, cdata in anc:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(cdata) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(cdata)
                t = sec + nsec * 1e-9 + to_monotonic
            elif level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(cdata) >= _U32.size:
                counts["dropped"] = max(counts.get("dropped", 0), _U32.unpack_from(cdata)[0])
        now = time.monotonic()  # after the read: a true stamp is older (the drain may be preempted)
        if t is None or not now - STAMP_MAX_AGE_S <= t <= now + 0.001:
            t = now
            counts["replaced"] = counts.get("replaced", 0) + 1
        seen.append((t, fid & 0x7FF, data[:dlc]))


class _Burst:
    """The wall-clock checks' frames as raw can_frame bytes, each (message, values,
    alive counter) encoded once: the rig sends the same few frames every 10 ms, and
    cantools' encoder costs about 1 ms a frame in the emulated VM, which made a burst
    of nine come every 35 ms instead of 10."""

    def __init__(self, codec: FrameCodec) -> None:
        self.codec = codec
        self.cache: dict[tuple, bytes] = {}
        self.counters: dict[str, int] = {}

    def frame(self, name: str, signals: dict[str, float]) -> bytes:
        c = self.counters.get(name, 0)
        self.counters[name] = (c + 1) & 0x0F
        key = (name, tuple(sorted(signals.items())), c)
        raw = self.cache.get(key)
        if raw is None:
            fid, data = self.codec.encode(name, signals, counter=c)
            raw = self.cache[key] = _CAN_FRAME.pack(fid, len(data), data.ljust(8, b"\0"))
        return raw


RIG_RT_PRIORITY = 50  # below the controller's (the Linux port takes SCHED_FIFO 80 when it may)


@contextlib.contextmanager
def _rig_on_time():
    """The rig's process on SCHED_FIFO while a wall-clock check runs, where it may (root):
    in the one-vCPU VM an ordinary process waits behind a flooder or the host's other
    work, and its late bursts leave the check inconclusive. The loop sleeps between
    bursts, so it cannot hog the CPU; SCHED_RESET_ON_FORK keeps the programs it starts
    (the controller, cangen) off the policy."""
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(RIG_RT_PRIORITY))
    except (OSError, AttributeError):  # no permission, or not Linux
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, old[0], old[1])


# The canary of hil_verdict.MachineLog: wakes every 10 ms on SCHED_FIFO 99 (where it
# may) and writes (deadline, lateness) for each wake-up over 2 ms late. Every 2 ms was
# too often in the emulated VM: its Python fell behind its own period, reported that
# as stalls and, on top of everyone, starved the rig. A wake-up it is already late for
# (no sleep) is not reported: that lateness may be its own.
_CANARY = """
import os, struct, sys, time
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
    fifo = 1.0
except (OSError, AttributeError):
    fifo = 0.0
out, parent, period, t_next = sys.stdout.buffer, os.getppid(), 0.01, time.monotonic()
out.write(struct.pack("=dd", -1.0, fifo))  # ready, and on SCHED_FIFO or not
out.flush()
while os.getppid() == parent:
    t_next += period
    pause = t_next - time.monotonic()
    if pause > 0:
        time.sleep(pause)
        now = time.monotonic()
        if now - t_next > 0.002:
            try:
                out.write(struct.pack("=dd", t_next, now - t_next))
                out.flush()
            except BrokenPipeError:
                break
    now = time.monotonic()
    t_next = max(t_next, now - period)
"""
_STALL = struct.Struct("=dd")
CANARY_READY_S = 10.0  # a Python start-up in the loaded emulated VM takes up to about 1 s


def _ksoftirqd_pids() -> list[int]:
    """The kernel's softirq threads (ksoftirqd/N): frames sent on vcan reach their
    receivers through them when the kernel defers its network work."""
    pids = []
    for comm in Path("/proc").glob("[0-9]*/comm"):
        with contextlib.suppress(OSError):
            if comm.read_text().startswith("ksoftirqd/"):
                pids.append(int(comm.parent.name))
    return sorted(pids)


def _schedstat(fd: int) -> tuple[int, int]:
    """(CPU time ns, run delay ns) from an open /proc/PID/schedstat."""
    fields = os.pread(fd, 128, 0).split()
    return int(fields[0]), int(fields[1])


class _Witness:
    """What the machine took from the controller while a wall-clock check runs
    (hil_verdict.MachineLog): the canary's stalls, and the run delay (time runnable,
    waiting for a CPU; /proc/PID/schedstat, files kept open, a read costs about 2 us)
    of the controller and of the kernel's softirq threads, sampled at each turn of the
    rig's loop. The latter matter: a starved ksoftirqd delivers the controller's frames
    late and in bunches, and holds a controller whose send waits for them. Started
    before the controller (`attach` names it), so its start-up is witnessed too; the
    controller's run delay counts from 0 at its start. A context manager: the canary
    and the files are closed however the check ends."""

    def __init__(self) -> None:
        self.canary = subprocess.Popen([sys.executable, "-c", _CANARY], stdout=subprocess.PIPE)
        self.buf = b""
        self.canary_fifo: bool | None = None
        self.stalls: list[tuple[float, float]] = []
        self.delays: list[tuple[float, int]] = []
        self.cpu: list[tuple[float, int]] = []
        self.ctrl_fd: int | None = None
        self.ctrl = (0, 0)
        self.soft_fds: list[int] = []
        self.soft: list[int] = []
        try:
            fd = self.canary.stdout.fileno()
            deadline = time.monotonic() + CANARY_READY_S
            while self.canary_fifo is None and time.monotonic() < deadline and self.canary.poll() is None:
                select.select([fd], [], [], 0.1)
                self._read()
            if self.canary_fifo is None:
                raise CanRigError(f"hil: the timing canary did not start within {CANARY_READY_S:g} s")
            os.set_blocking(fd, False)
            for p in _ksoftirqd_pids():
                with contextlib.suppress(OSError):
                    self.soft_fds.append(os.open(f"/proc/{p}/schedstat", os.O_RDONLY))
            self.soft = [0] * len(self.soft_fds)
            self.sample()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> _Witness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def attach(self, pid: int) -> None:
        """The controller, just started: its run delay and CPU time from now on."""
        with contextlib.suppress(OSError):
            self.ctrl_fd = os.open(f"/proc/{pid}/schedstat", os.O_RDONLY)

    def _read(self) -> None:
        with contextlib.suppress(BlockingIOError, OSError):
            self.buf += os.read(self.canary.stdout.fileno(), 65536)
        n = len(self.buf) // _STALL.size * _STALL.size
        for t, late in _STALL.iter_unpack(self.buf[:n]):
            if t < 0:
                self.canary_fifo = late > 0
            else:
                self.stalls.append((t, t + late))
        self.buf = self.buf[n:]

    def sample(self) -> None:
        if self.ctrl_fd is not None:
            with contextlib.suppress(OSError, ValueError, IndexError):  # the controller exited
                self.ctrl = _schedstat(self.ctrl_fd)
        for i, fd in enumerate(self.soft_fds):
            with contextlib.suppress(OSError, ValueError, IndexError):
                self.soft[i] = _schedstat(fd)[1]
        now = time.monotonic()
        self.delays.append((now, self.ctrl[1] + sum(self.soft)))
        self.cpu.append((now, self.ctrl[0]))
        self._read()

    def log(self, t0: float) -> MachineLog:
        return MachineLog(self.stalls, self.delays, self.cpu).shifted(t0)

    def close(self) -> None:
        """Idempotent; reads what the canary reported last."""
        if self.canary.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                self.sample()
            self.canary.kill()
        self.canary.wait()
        if not self.canary.stdout.closed:
            self.canary.stdout.close()
        for fd in [*self.soft_fds, *([self.ctrl_fd] if self.ctrl_fd is not None else [])]:
            os.close(fd)
        self.soft_fds, self.ctrl_fd = [], None


def _stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> str:
    """SIGTERM (and SIGCONT, if it was held), then its stop report; killed if it does
    not stop within timeout_s, so no check leaves a controller running."""
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGTERM)
    note = ""
    try:
        _, report = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, report = proc.communicate()
        note = f" (killed: no stop within {timeout_s:g} s)"
    return (report.decode(errors="replace") if isinstance(report, bytes) else report or "") + note


def _next_burst(t_next: float, now: float, period_s: float = 0.01) -> float:
    """The next burst's time after one due at t_next went out at `now`: on the 10 ms
    grid while less than half a period late; later, a period from now, so a late rig
    never sends bursts closer than half a period to catch up."""
    return t_next + period_s if now - t_next < period_s / 2 else now + period_s


def _report_stats(report: str) -> dict:
    return {k: int(v) for k, v in (x.split("=") for x in report.split() if "=" in x)}


RELEASED_AT_START_S = 0.5
RELEASE_FLAG = 1 << FLAG_BITS["DRIVER_RELEASE"]
# A gap this long between the rig's 10 ms bursts, or between the controller's PtCmd
# frames, and DRV_Pedal (10 ms, lost after 3 cycles) may have timed out: the machine,
# not the controller, stopped the drive (pyhil/tools/hil_verdict.py).
ON_TIME_GAP_S = 0.025
# A stretch of this long with both on time is enough to see drive torque: the release
# the controller may ask for first takes two VCU_Status periods (100 ms each).
DRIVE_WINDOW_S = 0.6
ATTEMPTS = 3  # a check the machine left inconclusive is run again, up to this often
PERIOD_S = 0.01
# hil_verdict.explained_overruns: a loss this much short of a period may still have
# made the controller miss one (its own wake-up latency).
OVERRUN_TOL_S = 0.002
# After the rig's last burst: its slowest input (20 ms cycle) is lost after 3 cycles,
# 60 ms, and the next task sends the safe commands (the rest: a period and the stamps).
# SAFE_LATEST_S holds on any machine: a controller never safe by then fails.
SAFE_AFTER_S, SAFE_LATEST_S = 0.1, 1.0
# Periods the controller may have missed before the rig's first sample (its start).
OVERRUN_START_SLACK = 2
# A controller on the CPU for this share of a stretch this long, the canary on time,
# does not yield (its 10 ms task takes a few % of the emulated vCPU).
HOG_SHARE, HOG_MIN_S = 0.8, 0.05
# A machine is quiet (hil.py _quiet) while the witnesses saw it take at most this from
# the controller and the rig sent its bursts at most this far apart.
QUIET_LOST_MS, QUIET_RIG_GAP_S = 50.0, 0.05


def _quiet(sent_at: list[float], machine: MachineLog, lo: float, hi: float) -> tuple[bool, str]:
    """Whether the machine was quiet over [lo, hi]: the witnesses saw it take at most
    QUIET_LOST_MS from the controller, and the rig's bursts came at most QUIET_RIG_GAP_S
    apart. Only then is a failure to keep time the controller's: the witnesses cannot see
    everything a busy machine does (a rig decoding a backlog, the kernel's deferred
    network work)."""
    lost_ms = 1000.0 * machine_lost_s(machine, lo, hi)
    inside = [t for t in sent_at if lo <= t <= hi]
    gap_ms = 1000.0 * max((b - a for a, b in itertools.pairwise(inside)), default=0.0)
    quiet = lost_ms <= QUIET_LOST_MS and gap_ms <= 1000.0 * QUIET_RIG_GAP_S
    return quiet, f"the machine took {lost_ms:.0f} ms from the controller, the rig's largest gap {gap_ms:.0f} ms"


def _judge_hogging(machine: MachineLog, failed: list[str]) -> None:
    """A controller that keeps the CPU (HOG_SHARE of HOG_MIN_S or more, the canary on
    time): on the one-vCPU VM it starves the rig, which then looks like a busy machine,
    so this is judged on its own."""
    for a, b in hogged(machine, HOG_MIN_S, HOG_SHARE)[:1]:
        failed.append(f"the controller held the CPU for {HOG_SHARE:.0%} or more of {1000 * (b - a):.0f} ms "
                      f"from {a:.2f} s (the machine not stalled): a task that does not yield")


def _judge_timing(sent_at: list[float], pt_at: list[float], machine: MachineLog, lo: float, hi: float,
                  failed: list[str], unsure: list[str]) -> list[tuple[float, float]]:
    """The stretches of [lo, hi] where rig and controller were both on time, where a
    gap in the controller's PtCmd counts only if the machine explains it. A gap it does
    not explain is a failure (the controller went silent) on a quiet machine (_quiet),
    and unjudged on a busy one."""
    quiet, how = _quiet(sent_at, machine, lo, hi)
    # On a busy machine every PtCmd gap ends a stretch: a loss the witnesses missed may
    # have timed the inputs out.
    ctrl, silent = controller_windows(pt_at, lo, hi, ON_TIME_GAP_S, machine, split_unexplained=not quiet)
    if silent:
        where = failed if quiet else unsure
        gaps = ", ".join(f"{1000 * (b - a):.0f} ms from {a:.2f} s ({1000 * lost:.0f} ms explained)"
                         for a, b, lost in silent[:3]) + (f" and {len(silent) - 3} more" if len(silent) > 3 else "")
        where.append(f"no PtCmd for {gaps}; {how}" + ("" if quiet else ": not judged"))
    return intersect(on_time_windows(sent_at, lo, hi, ON_TIME_GAP_S), ctrl)


def _safe_from(seen: list[dict], t_from: float) -> bool:
    """Every command after t_from (s) safe: no torque, the clutch open, work mode 0; and
    at least one PtCmd and one AuxCmd there."""
    pt = [d for d in seen if d["t"] > t_from and "tm_trq_req_dNm" in d]
    aux = [d for d in seen if d["t"] > t_from and "work_mode" in d]
    return bool(pt) and bool(aux) and all(
        d["tm_trq_req_dNm"] == 0 and d["isg_trq_req_dNm"] == 0 and d["eng_trq_req_dNm"] == 0 and d["clutch_req"] == 0
        for d in pt) and all(d["work_mode"] == 0 for d in aux)


def _realtime_once(iface: str, seconds: float) -> dict:
    """One run of check_realtime; its verdict is INCONCLUSIVE when the machine never let
    rig and controller keep time together for DRIVE_WINDOW_S."""
    codec = FrameCodec()
    burst = _Burst(codec)
    seen: list[dict] = []  # decoded controller commands, with "t" since the start
    sent_at: list[float] = []  # the rig's own send times (since the start)
    obs_counts: dict[str, int] = {}
    frames = {
        "DRV_Pedal": {"acc_pedal_pml": 20.0}, "CHS_Speed": {"veh_spd_c01kmh": 20.0},
        "TMC_Status": {"tm_spd_rpm": 609}, "TMC_Limits": {"tm_trq_mot_max_dNm": 1300, "tm_trq_gen_max_dNm": 1300},
        "ISG_Status": {}, "ISG_Limits": {"isg_trq_mot_max_dNm": 600, "isg_trq_gen_max_dNm": 600},
        "ECU_Status": {}, "BMS_Status": {"soc_c01pct": 50.0, "pack_v_dV": 330},
        "BMS_Limits": {"p_dis_max_hW": 100, "p_chg_max_hW": 60},
    }
    with contextlib.ExitStack() as stack:
        # The witness first, so the controller's start-up is witnessed; the controller
        # stopped before the witness and the sockets close, however the loop ends.
        witness = stack.enter_context(_Witness())
        obs = stack.enter_context(_raw_can(iface, (_PTCMD, _AUXCMD, _VCU_STATUS)))
        feed = stack.enter_context(_raw_can(iface, ()))  # sends only
        proc = start_controller(iface, "realtime")
        witness.attach(proc.pid)
        stopped_report: list[str] = []
        stack.callback(lambda: stopped_report or stopped_report.append(_stop(proc)))
        status_flags = 0
        t_start = time.monotonic()
        t_next = t_start
        while (now := time.monotonic()) < t_start + seconds + SAFE_LATEST_S + 0.5:
            witness.sample()
            if now < t_start + seconds and now >= t_next:
                # The driver's foot is off the accelerator for the first 0.5 s, and when the
                # controller asks for it (DRIVER_RELEASE in VCU_Status): after its start or a
                # lost source it drives only once it has seen it released (R4).
                lift = now - t_start < RELEASED_AT_START_S or status_flags & RELEASE_FLAG
                frames["DRV_Pedal"]["acc_pedal_pml"] = 0.0 if lift else 20.0
                sent = 0
                for name, sig in frames.items():
                    with contextlib.suppress(OSError):  # a full queue: the burst is not on time
                        sent += feed.send(burst.frame(name, sig)) > 0
                if sent == len(frames):
                    sent_at.append(now - t_start)
                t_next = _next_burst(t_next, now)
            wait_s = min(0.002, t_next - time.monotonic()) if now < t_start + seconds else 0.002
            select.select([obs], [], [], max(0.0, wait_s))
            got: list = []
            _drain(obs, got, obs_counts)
            for t, fid, data in got:
                d = codec.decode(fid, data)
                if fid == _VCU_STATUS:
                    status_flags = int(d["fault_flags"])
                    continue
                seen.append({"t": t - t_start, **d})
                if fid == _PTCMD:
                    # Ideal machines: they report the torque last commanded (the
                    # controller's torque monitoring compares the two).
                    frames["TMC_Status"]["tm_trq_act_dNm"] = d["tm_trq_req_dNm"]
                    frames["ISG_Status"]["isg_trq_act_dNm"] = d["isg_trq_req_dNm"]
                    frames["ECU_Status"]["eng_trq_act_dNm"] = d["eng_trq_req_dNm"]
        stopped_report.append(_stop(proc))
        witness.sample()
    report = stopped_report[0]
    report = report.strip()
    stats = _report_stats(report)
    machine = witness.log(t_start)
    lo, hi = 1.0, seconds - 0.2
    pt_at = [d["t"] for d in seen if "tm_trq_req_dNm" in d]
    failed: list[str] = []
    unsure: list[str] = []
    dropped = obs_counts.get("dropped", 0)
    if dropped:
        unsure.append(f"the rig's observer dropped {dropped} of the controller's frames (held off the CPU)")
    on_time = _judge_timing(sent_at, pt_at, machine, lo, hi, failed if dropped == 0 else unsure, unsure)
    # Torque is looked for where it is judged: inside the stretches on time.
    torque_on_time = any(d["tm_trq_req_dNm"] > 0 for d in seen if "tm_trq_req_dNm" in d
                         and any(a <= d["t"] <= b for a, b in on_time if b - a >= DRIVE_WINDOW_S))
    _judge_hogging(machine, failed)
    # After the rig's last burst the controller loses its inputs and must send the safe
    # commands: no torque, the clutch open, work mode 0. From SAFE_AFTER_S plus what the
    # machine took from it then, on a quiet machine; from SAFE_LATEST_S, on any.
    last_burst = sent_at[-1] if sent_at else seconds
    lost_after = machine_lost_s(machine, last_burst, last_burst + SAFE_LATEST_S)
    safe_from = last_burst + SAFE_AFTER_S + lost_after
    safe_after = _safe_from(seen, safe_from)
    safe_late = _safe_from(seen, last_burst + SAFE_LATEST_S)
    stopped = "stopped by SIGTERM" in report
    gap_ms = round(1000.0 * max((b - a for a, b in itertools.pairwise(sent_at)), default=0.0), 1)
    machine_lost_ms = round(1000.0 * machine_lost_s(machine, 0.0, seconds + SAFE_LATEST_S + 0.5), 1)
    if longest(on_time) < DRIVE_WINDOW_S:
        unsure.append(f"the machine never kept time for {DRIVE_WINDOW_S} s between {lo:g} s and {hi:g} s (rig and "
                      f"controller both within {ON_TIME_GAP_S * 1000:g} ms for at most {longest(on_time):.2f} s; "
                      f"the rig's largest gap {gap_ms} ms): the inputs may time out, and zero torque is then right")
    elif not torque_on_time:
        failed.append(f"no drive torque while rig and controller kept time ({longest(on_time):.2f} s at most, "
                      f"between {lo:g} s and {hi:g} s)")
    # Missed periods beyond what the witnesses explain are the controller's (a task
    # longer than its period) when the machine was otherwise quiet; on a busy machine a
    # loss they did not see (a send held by the kernel) cannot be ruled out.
    overruns, allowed = stats.get("overruns"), explained_overruns(machine, PERIOD_S, OVERRUN_TOL_S)
    if overruns is not None and overruns > allowed + OVERRUN_START_SLACK:
        quiet, how = _quiet(sent_at, machine, 0.0, seconds)
        (failed if quiet else unsure).append(f"the controller missed {overruns} periods, the machine's own stalls "
                                             f"explain {allowed}; {how}" + ("" if quiet else ": not judged"))
    if not safe_late:
        failed.append(f"commands not safe (torque 0, clutch open, work mode 0) from {SAFE_LATEST_S:g} s after the "
                      "rig's last burst")
    elif not safe_after:
        quiet, how = _quiet(sent_at, machine, last_burst - 0.1, last_burst + SAFE_LATEST_S)
        (failed if quiet else unsure).append(
            f"commands not safe from {safe_from - last_burst:.2f} s after the rig's last burst ({SAFE_AFTER_S:g} s "
            f"and {1000 * lost_after:.0f} ms the machine took); {how}" + ("" if quiet else ": not judged"))
    if not stopped:
        failed.append("the controller did not report a clean stop on SIGTERM")
    return {
        **verdict(failed, unsure),
        "rig_send_gap_max_ms": gap_ms,
        "on_time_s": round(longest(on_time), 2),
        "drove_with_torque": torque_on_time,
        "safe_after_rig_silent": safe_after,
        "period_err_p50_us": stats.get("period_err_p50_us"),
        "period_err_p99_us": stats.get("period_err_p99_us"),
        "period_err_max_us": stats.get("period_err_max_us"),
        "overruns": overruns,
        "overruns_machine_explains": allowed,
        "machine_lost_ms": machine_lost_ms,
        "stamps_replaced": obs_counts.get("replaced", 0),
        "observer_dropped": obs_counts.get("dropped", 0),
        "canary_fifo": witness.canary_fifo,
        "steps": stats.get("steps"),
        "controller_report": report,
    }


def _attempts(run_once, attempts: int = ATTEMPTS) -> dict:
    """run_once() until its verdict is not INCONCLUSIVE, at most `attempts` times (at
    least once); the last result, with how many runs it took and why the earlier ones
    were inconclusive."""
    earlier: list[str] = []
    for n in range(1, max(1, attempts) + 1):
        result = run_once()
        if result["verdict"] != INCONCLUSIVE or n >= attempts:
            break
        earlier.append(result["inconclusive"])
        log.info("inconclusive (%s); again (%d of %d)", result["inconclusive"], n + 1, attempts)
    return {**result, "attempts": n, "earlier_inconclusive": earlier}


def check_realtime(iface: str, seconds: float = 4.0) -> dict:
    """Controller on its own clock; the rig feeds a healthy 20 km/h drive (the machines
    report the torque commanded), then goes silent; the controller must fall back to
    the safe state. Judged while rig and controller kept time (hil_verdict)."""
    with _rig_on_time() as rt:
        return {**_attempts(lambda: _realtime_once(iface, seconds)), "rig_sched_fifo": rt}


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


# The controller is held (SIGSTOP) at the flood's start until this many frames are on
# the bus: several times what its socket queues with Linux's default buffer (a few
# hundred), however slow the flooder; waited for at most HOLD_MAX_S.
HOLD_FRAMES, HOLD_MAX_S = 2000, 10.0


def _port_flood_and_stop(iface: str, program: Path, flood_s: float, cangen: bool = True) -> dict:
    """Realtime controller at standstill with the brake held (work mode PURE_ELECTRIC,
    friction brake on), a flood of bad frames, healthy again, then SIGTERM while the
    rig still drives. At the flood's start the controller is stopped (SIGSTOP) until
    HOLD_FRAMES are on the bus, so its socket fills and overflows however slow the
    flooder is: continued, the task meets a full queue and must read it at its budget,
    not all at once. The task must keep its period through the flood (PtCmd frames
    counted), every frame lost at the socket must be in rx_overflow (frames put on the
    interface, from its tx_packets, against those the controller read), and the last
    PtCmd and AuxCmd on the bus must be the safe ones, sealed and in sequence. What a
    loaded machine leaves unjudged (a flood too slow to exceed the budget, a feed too
    late for the controller to drive again) makes it INCONCLUSIVE (hil_verdict)."""
    codec = FrameCodec()
    healthy = {
        "DRV_Pedal": {"brk_pedal_pml": 30.0}, "CHS_Speed": {}, "TMC_Status": {},
        "TMC_Limits": {"tm_trq_mot_max_dNm": 1300, "tm_trq_gen_max_dNm": 1300}, "ISG_Status": {},
        "ISG_Limits": {"isg_trq_mot_max_dNm": 600, "isg_trq_gen_max_dNm": 600}, "ECU_Status": {},
        "BMS_Status": {"soc_c01pct": 50.0, "pack_v_dV": 330}, "BMS_Limits": {"p_dis_max_hW": 100, "p_chg_max_hW": 60},
    }
    burst = _Burst(codec)
    seen: list = []
    obs_counts: dict[str, int] = {}  # _drain's
    sent_at: list[float] = []  # the healthy feed's send times
    flood = None
    flooder_exit = None
    with contextlib.ExitStack() as stack:
        witness = stack.enter_context(_Witness())  # first: the controller's start is witnessed
        obs = stack.enter_context(_raw_can(iface, (_PTCMD, _AUXCMD)))
        feed = stack.enter_context(_raw_can(iface, ()))  # sends only
        tx0 = _tx_packets(iface)  # nothing but the controller sends until it is up
        proc = subprocess.Popen([str(program), "--iface", iface, "--clock", "realtime", "--quiet"],
                                stderr=subprocess.PIPE, text=True)
        witness.attach(proc.pid)
        stopped_report: list[str] = []

        def stop() -> None:  # the flooder, then the controller (continued first, if held)
            if flood is not None and flood.poll() is None:
                flood.kill()
                flood.wait(5.0)
            if not stopped_report:
                stopped_report.append(_stop(proc))

        stack.callback(stop)
        t_up = time.monotonic() + 5.0
        while not seen and time.monotonic() < t_up and proc.poll() is None:
            time.sleep(0.005)
            _drain(obs, seen, obs_counts)
        if not seen:
            raise CanRigError(f"port check: no command from {program} within 5 s")
        t0 = time.monotonic()
        # The flood's phases: held from t_flood until HOLD_FRAMES are on the bus (or
        # HOLD_MAX_S), then flood_s with the controller running, then 1.5 s calm.
        t_flood = t0 + 0.5
        t_resume = t_calm = t_stop = t_flood + HOLD_MAX_S + flood_s + 1.5
        # While held only the flooder and the rig send (the controller is stopped), so
        # the flood's frames are the interface's count less the rig's own.
        t_next, flooder, held, tx_held, held_frames, fed = t0, "", False, 0, 0, 0
        while time.monotonic() < t_stop:
            now = time.monotonic()
            witness.sample()
            if flood is None and now >= t_flood:
                proc.send_signal(signal.SIGSTOP)
                held, tx_held, fed = True, _tx_packets(iface), 0
                flood, flooder = _flooder(iface, HOLD_MAX_S + flood_s, cangen)
            if held and (_tx_packets(iface) - tx_held - fed >= HOLD_FRAMES or now >= t_flood + HOLD_MAX_S):
                held_frames = _tx_packets(iface) - tx_held - fed
                flooder_exit = flood.poll() if flood is not None else None
                proc.send_signal(signal.SIGCONT)
                held, t_resume = False, now
                t_calm, t_stop = now + flood_s, now + flood_s + 1.5
            if flood is not None and now >= t_calm and flood.poll() is None:
                flood.terminate()
                flood.wait(5.0)
            if now >= t_next:
                sent = 0
                for name, sig in healthy.items():
                    with contextlib.suppress(OSError):  # ENOBUFS under the flood: not on the bus
                        sent += feed.send(burst.frame(name, sig)) > 0
                fed += sent
                if sent == len(healthy):  # a burst not all on the bus is not on time
                    sent_at.append(now)
                t_next = _next_burst(t_next, now)
            _drain(obs, seen, obs_counts)
            time.sleep(0.002)
        stop()
        witness.sample()
        time.sleep(0.05)
        _drain(obs, seen, obs_counts)
    report = stopped_report[0].strip()
    st = _report_stats(report)
    offered = _tx_packets(iface) - tx0 - st.get("tx_frames", 0)  # frames others put on the bus
    lost = offered - st.get("rx_frames", 0)
    pt = [(t, d) for t, i, d in seen if i == _PTCMD]
    aux = [(t, d) for t, i, d in seen if i == _AUXCMD]

    def rate(a: float, b: float) -> float:  # PtCmd frames per 10 ms period in [a, b]
        return round(sum(1 for t, _ in pt if a <= t <= b) / ((b - a) / 0.01), 3)

    rates = {"before": rate(t0 + 0.1, t_flood), "flood": rate(t_resume + 0.1, t_calm),
             "after": rate(t_calm + 0.1, t_stop)}
    # Against the calm phases: the emulated guest on a loaded host misses periods of its
    # own, flood or not (calm rates of 0.48-0.98 were seen), so this only guards against
    # starvation; tests/test_vcu_program.py checks the budget itself, deterministically.
    period_kept = rates["flood"] >= 0.5 * max(rates["before"], rates["after"])
    # The flood must have been more than the budget takes (cangen always is in the VM;
    # a Python flooder there is not), and then every lost frame must be counted.
    flood_effective = st.get("rx_deferred", 0) > 0 and lost > 0
    overflow_counted = abs(st.get("rx_overflow", 0) - lost) <= 30 + lost // 100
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
    failed, unsure = [], []
    if lost > 30:  # beyond the count's slack (frames in flight at the stop)
        # Frames lost while the controller was held: its queue held far more than the
        # 64-frame budget, so a task that never deferred read past its budget.
        if st.get("rx_deferred", 0) == 0:
            failed.append(f"{lost} frames lost but no tick ended at the receive budget (rx_deferred 0)")
        if not period_kept:
            failed.append(f"the task starved under the flood (PtCmd per 10 ms {rates})")
        if not overflow_counted:
            failed.append(f"{lost} frames lost at the socket, rx_overflow {st.get('rx_overflow', 0)}")
    else:
        unsure.append(f"the flood ({flooder}) never exceeded the receive budget ({lost} frames lost, "
                      f"rx_deferred {st.get('rx_deferred', 0)}): "
                      + (f"the flooder put only {held_frames} frames on the bus in {HOLD_MAX_S:g} s while the "
                         "controller was held (a loaded machine)" if held_frames < HOLD_FRAMES else
                         f"{held_frames} frames came while the controller was held and its socket kept them all "
                         "(a receive buffer above Linux's default, net.core.rmem_default?)"))
    if flooder_exit is not None:
        failed.append(f"the flooder ({flooder}) had exited (code {flooder_exit}) before the controller was continued")
    # The task keeps its period before the flood and from just after the hold to the
    # end: a silence the machine does not explain is the controller's (hil_verdict).
    machine = witness.log(t0)
    rel_sent, rel_pt = [t - t0 for t in sent_at], [t - t0 for t, _ in pt]
    # Frames the rig's own socket dropped (it was held off the CPU for seconds) make
    # gaps and counts of its own: what depends on every frame is then unsure.
    dropped = obs_counts.get("dropped", 0)
    counted = failed if dropped == 0 else unsure
    if dropped:
        unsure.append(f"the rig's observer dropped {dropped} of the controller's frames (held off the CPU)")
    _judge_hogging(machine, failed)
    _judge_timing(rel_sent, rel_pt, machine, 0.1, t_flood - t0, counted, unsure)
    calm = _judge_timing(rel_sent, rel_pt, machine, t_resume - t0 + 0.05, t_stop - t0, counted, unsure)
    calm = intersect(calm, [(t_calm - t0, t_stop - t0)])
    if not recovered:
        # Driving again needs the healthy feed: the controller's inputs time out when the
        # rig sends late, and it then rightly stays in work mode 0.
        (failed if longest(calm) >= DRIVE_WINDOW_S else unsure).append(
            f"work mode 0 to the end after the flood (rig and controller kept time for {longest(calm):.2f} s of it)")
    for ok, what, where in (
            (stop_frames, f"{len(pt)} PtCmd and {len(aux)} AuxCmd for {st.get('steps')} tasks (one stop frame each "
             "expected)", counted), (sealed, "stop frames not sealed", failed),
            (in_sequence, "stop frames not in sequence", counted),
            (safe_pt, f"last PtCmd not safe: {last_pt}", failed), (safe_aux, f"last AuxCmd not safe: {last_aux}", failed),
            ("stopped by SIGTERM" in report, "no clean stop on SIGTERM", failed)):
        if not ok:
            where.append(what)
    return {
        **verdict(failed, unsure),
        "flood_effective": flood_effective,
        "flooder": flooder,
        "frames_while_held": held_frames,
        "flood_s": flood_s,
        "frames_offered": offered,
        "frames_read": st.get("rx_frames"),
        "frames_lost": lost,
        "rx_overflow": st.get("rx_overflow"),
        "rx_deferred_ticks": st.get("rx_deferred"),
        "rx_bad_e2e": st.get("rx_bad_e2e"),
        "stamps_replaced": obs_counts.get("replaced", 0),
        "observer_dropped": obs_counts.get("dropped", 0),
        "canary_fifo": witness.canary_fifo,
        "ptcmd_per_10ms": rates,
        "steps": st.get("steps"),
        "overruns": st.get("overruns"),
        "last_ptcmd": last_pt,
        "last_auxcmd": last_aux,
        "auxcmd_before": prev_aux,
        "driving_again_after_flood": recovered,
        "stop_frames_after_last_task": stop_frames,
        "stop_frames_sealed": sealed,
        "stop_frames_in_sequence": in_sequence,
        "controller_report": report,
    }


RESUMED_FRAMES = 10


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
        # Resumed: ten tasks' PtCmd after the link is up again; waited for up to 3 s, as a
        # loaded machine may hold the controller off the CPU for a while.
        while sum(1 for t, _, _ in seen if t > t_up) < RESUMED_FRAMES and time.monotonic() < t_up + 3.0:
            time.sleep(0.02)
            _drain(obs, seen)
        after_up = [t for t, _, _ in seen if t > t_up]
        resumed = len(after_up) >= RESUMED_FRAMES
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
        and alive_while_down and cpu_pct < 50.0 and resumed and st.get("tx_errors", 0) > 0
        and proc.returncode == 4,
        "down_at_start": down_at_start,
        # A busy retry loop would hold a CPU at about 100 %; the 10 ms task alone costs
        # a few % in the emulated guest (up to about 20 % on a loaded host).
        "cpu_pct_while_up": round(cpu_up_pct, 1),
        "cpu_pct_while_down": round(cpu_pct, 1),
        "resumed": resumed,
        "first_ptcmd_after_up_ms": round(1000.0 * (after_up[0] - t_up), 1) if after_up else None,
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
    def flood_once() -> dict:
        try:
            return _port_flood_and_stop(iface, program, flood_s)
        except (OSError, IndexError, KeyError, subprocess.SubprocessError, CanRigError) as exc:
            return {**verdict([repr(exc)], []), "error": repr(exc)}

    # The rig stays an ordinary process here: on SCHED_FIFO it would take the CPU from
    # the flooder, and the hold, not the rig's timing, makes the flood count.
    out["flood_and_stop"] = _attempts(flood_once)
    if os.geteuid() == 0 and subprocess.run(["modprobe", "vcan"], capture_output=True).returncode == 0:
        try:
            out["link"] = _port_link_down_and_removed("vcanport0", program)
        except (OSError, subprocess.SubprocessError) as exc:
            out["link"] = {"pass": False, "error": repr(exc)}
        out["link"]["verdict"] = PASS if out["link"]["pass"] else FAIL
    else:
        out["link"] = {"verdict": SKIPPED, "pass": True, "why": "", "inconclusive": "",
                       "skipped": "needs root to make and break an interface"}
    out["verdict"] = worst([out["flood_and_stop"]["verdict"], out["link"]["verdict"]])
    out["pass"] = out["verdict"] in (PASS, SKIPPED)
    return out


def write_report(out: Path, checks: dict) -> Path:
    """hil_report.md: a table of the checks (verdict, figures, reason), then each
    check's record as in hil_checks.json."""
    lines = ["# HIL regression (SocketCAN)", "", f"Interface: {checks['iface']}; scenario: {checks['scenario']}", "",
             "| check | verdict | figures | reason |", "|---|---|---|---|"]
    names = [n for n in CHECKS if n in checks]
    for name in names:
        c = checks[name]
        cells = (name, f"**{c['verdict']}**", _figures(name, c) or "-", _reason(name, c) or "-")
        lines.append("| " + " | ".join(x.replace("|", "/") for x in cells) + " |")
    lines += ["", "INCONCLUSIVE: the machine did not keep time well enough to judge that part (the reason",
              "column, `inconclusive` in the record); it fails the run only under `pyhil hil --strict`",
              "(make hil HIL_STRICT=1). In a record, `pass` is the measurement's own result and `verdict`",
              "what it counts as. Plots and the lockstep run's report: lockstep/report.md (from `pyhil run`).", ""]
    for name in names:
        lines += [f"## {name}: {checks[name]['verdict']}", "", "```json", json.dumps(checks[name], indent=2), "```", ""]
    path = out / "hil_report.md"
    path.write_text("\n".join(lines))
    return path


def summary(name: str, c: dict) -> str:
    """One line for check `name`: its verdict, why, and its figures."""
    reason, detail = _reason(name, c), _figures(name, c)
    return f"hil: {name} {c['verdict']}" + (f": {reason}" if reason else "") + (f" ({detail})" if detail else "")


def _reason(name: str, c: dict) -> str:
    reason = c.get("why") or c.get("inconclusive") or ""
    if name == "port":
        reason = "; ".join(f"{k}: {c[k].get('why') or c[k].get('inconclusive')}" for k in ("flood_and_stop", "link")
                           if c[k]["verdict"] in (FAIL, INCONCLUSIVE))
        if c["link"]["verdict"] == SKIPPED:
            reason = "; ".join(x for x in (reason, f"link {SKIPPED}: {c['link'].get('skipped')}") if x)
    return reason


def _figures(name: str, c: dict) -> str:
    figures = {
        "lockstep": lambda: f"{c['lockstep_speed_x']}x real time, max velocity difference to sim "
                            f"{c['table3_vs_sim']['max_err_mps']:.4f} m/s",
        "controller_death": lambda: f"noticed after {c['noticed_after_ms']} ms, torque zero after "
                                    f"{c['plant_torque_zero_after_ms']} ms",
        "realtime": lambda: f"period error p50 {c['period_err_p50_us']} us, p99 {c['period_err_p99_us']} us, max "
                            f"{c['period_err_max_us']} us, {c['overruns']} missed periods ({c.get('overruns_machine_explains')} "
                            f"of them explained by the machine's own stalls); runs {c['attempts']}",
        "faults": lambda: f"{len(c['fault_verdicts'])} fault verdicts as in sim",
        "port": lambda: (lambda f: f"PtCmd per 10 ms {f.get('ptcmd_per_10ms')}, {f.get('frames_lost')} frames lost, "
                                   f"rx_overflow {f.get('rx_overflow')}; runs {f.get('attempts')}")(c["flood_and_stop"]),
    }
    try:
        return figures[name]()
    except (KeyError, TypeError):  # a check that failed before its figures (an exception)
        return ""


def _checks_arg(text: str) -> tuple[str, ...]:
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    unknown = [n for n in names if n not in CHECKS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown check {', '.join(unknown) or '(none)'}; the checks: "
                                         + ", ".join(CHECKS))
    return names


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """`pyhil hil`'s options."""
    ap.add_argument("--iface", default="vcan0", help="the SocketCAN interface (default vcan0)")
    ap.add_argument("--scenario", type=Path, help="the lockstep scenario (default: the checkout's "
                    f"{DEFAULT_SCENARIO})")
    ap.add_argument("--out", type=output_dir, help="report directory (default: the checkout's results/hil)")
    ap.add_argument("--only", type=_checks_arg, default=CHECKS, metavar="CHECK[,CHECK]",
                    help=f"run these checks only (default all: {','.join(CHECKS)})")
    ap.add_argument("--strict", action="store_true", help="fail on an INCONCLUSIVE check too (a check on the wall "
                    "clock that the machine did not keep time for; for a dedicated bench)")


def run(args: argparse.Namespace) -> int:
    """`pyhil hil` (make hil): 0 when no check fails (and under --strict none is
    inconclusive), 1 otherwise."""
    root = checkout()
    out = args.out or root / "results" / "hil"
    scenario = args.scenario or root / DEFAULT_SCENARIO
    out.mkdir(parents=True, exist_ok=True)
    only = set(args.only)
    try:
        sc = load_scenario(scenario)
        checks = {"iface": args.iface, "scenario": sc.name}
        steps = (
            ("lockstep", f"lockstep regression on {args.iface} ({sc.cycle.duration_s:.0f} simulated s)",
             lambda: check_lockstep(sc, args.iface, out)),
            ("controller_death", "controller death", lambda: check_controller_death(sc, args.iface, out)),
            ("realtime", "realtime clock", lambda: check_realtime(args.iface)),
            ("faults", f"fault scenario {FAULT_SCENARIO.name} (controller restarts)",
             lambda: check_faults(f"socketcan:{args.iface}", out)),
            ("port", "the port on a real socket (flood, stop commands, link down)", lambda: check_port(args.iface)),
        )
        for name, what, check in steps:
            if name in only:
                log.info("%s ...", what)
                c = check()
                c.setdefault("verdict", PASS if c["pass"] else FAIL)
                checks[name] = c
    except (OSError, subprocess.SubprocessError) as exc:
        # The regression drives sockets, processes and interfaces: their failures are
        # the environment's (no vcan, no permission), reported as such.
        raise UserError(f"hil: {exc}") from exc
    (out / "hil_checks.json").write_text(json.dumps(checks, indent=2) + "\n")
    if "lockstep" in only:
        try:
            from pyhil.report.run import write_report as run_report

            run_report(out / "lockstep")
        except UserError as exc:
            log.warning("report: %s", exc)
    report = write_report(out, checks)
    for name in CHECKS:
        if name in checks:
            print(summary(name, checks[name]))
    verdicts = [checks[n]["verdict"] for n in CHECKS if n in checks]
    if INCONCLUSIVE in verdicts:
        print("hil: INCONCLUSIVE counts as a failure (--strict)" if args.strict else
              "hil: INCONCLUSIVE is no failure (--strict, or make hil HIL_STRICT=1, makes it one)")
    print(f"hil: report {report}")
    return 0 if overall(verdicts, args.strict) else 1
