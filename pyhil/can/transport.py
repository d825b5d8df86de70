"""The rig on a real CAN interface through python-can (`--bus INTERFACE:CHANNEL[@BITRATE]`).

`socketcan:vcan0` (or `socketcan:can0` with a USB adapter) starts the controller
program `build/host/vcu --clock lockstep` on the same interface, unless `attach` is
set (a controller already running, or on real hardware). Any other python-can
interface works the same way (`slcan:/dev/ttyACM0@500000`, `pcan:PCAN_USBBUS1`, ...)
with a controller attached to that bus. `virtual:NAME` is python-can's in-process
virtual bus: the controller then runs in-process as a node on it (`VirtualController`),
which tests this whole path without any CAN hardware or kernel support.

Lockstep: for each 10 ms step the rig sends its due frames, then RIG_Sync (with the
step number); the controller runs its task and answers; the rig waits for the
controller's VCU_AuxCmd before the plant moves on (VCU_Status, every tenth step, follows
it and is read with the next step's replies). A second socket monitors the interface:
every frame on it goes into the bus statistics and the logs (BLF and candump format),
stamped with the simulated time of its step.

Nothing here depends on how fast the machine is: the rig waits for a reply as long as
`reply_timeout_s` (10 s), in short receive slices, and between slices asks the
controller's process (or node thread) whether it is still there. A dead controller is
so noticed within about one slice, a slow one is simply waited for. The controller
program is started and then waited for until it reports on stderr that it runs.
"""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import threading
import time
from pathlib import Path

import can

from pyhil.can.busstats import BusStats
from pyhil.can.dbc import AUXCMD_ID, SYNC_ID, VCU_IDS, load_dbc
from pyhil.controller import Vcu
from pyhil.errors import UserError
from pyhil.resources import program

REPLY_TIMEOUT_S = 10.0  # how long a live controller may take to answer one step (or to start)
POLL_S = 0.01  # receive slice; the controller's process is checked between slices


class CanRigError(UserError):
    """The bus or the controller failed; the message says what and what to do."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.t_monotonic = time.monotonic()  # when it was noticed


class ControllerLostError(CanRigError):
    """The controller's process exited (or its node thread ended) during a run."""


def vcu_program() -> Path:
    """The controller program of the host build (pyhil.resources: the build directory)."""
    return program("vcu")


def start_controller(iface: str, clock: str, timeout_s: float = REPLY_TIMEOUT_S) -> subprocess.Popen:
    """Start `vcu --iface IFACE --clock CLOCK` and wait until it is on the bus: it prints
    one line on stderr once its socket is bound. Its stop report comes at exit
    (`proc.communicate()`, bytes)."""
    exe = vcu_program()
    if not exe.is_file():
        raise CanRigError(f"{exe}: controller program not built; run `make build`")
    proc = subprocess.Popen([str(exe), "--iface", iface, "--clock", clock], stderr=subprocess.PIPE)
    fd = proc.stderr.fileno()
    line = b""
    deadline = time.monotonic() + timeout_s
    while b"\n" not in line:
        if proc.poll() is not None:
            rest = proc.stderr.read() or b""
            text = (line + rest).decode(errors="replace").strip()
            raise CanRigError(f"the controller program exited at start (code {proc.returncode}): {text}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise CanRigError(f"the controller program did not report running within {timeout_s:g} s")
        ready, _, _ = select.select([fd], [], [], POLL_S)
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:
                time.sleep(POLL_S)  # stderr closed: its exit follows
            line += chunk
    return proc


def interface_names() -> list[str]:
    """The interface names python-can knows (its own and its plugins')."""
    from can.interfaces import VALID_INTERFACES

    return sorted(VALID_INTERFACES)


def parse_bus(spec: str) -> tuple[str, str, int]:
    """'interface:channel[@bitrate]' as python-can takes them; bitrate default 500k.
    An interface python-can does not know is refused here, before anything is opened."""
    if ":" not in spec:
        raise CanRigError(f"bus {spec!r}: expected ideal, sim or INTERFACE:CHANNEL[@BITRATE]")
    interface, rest = spec.split(":", 1)
    channel, _, rate = rest.partition("@")
    if not interface or not channel:
        raise CanRigError(f"bus {spec!r}: expected INTERFACE:CHANNEL[@BITRATE], e.g. socketcan:vcan0")
    if interface not in interface_names():
        raise CanRigError(f"bus {spec!r}: no python-can interface {interface!r}; valid interfaces: "
                          f"{', '.join(interface_names())}")
    try:
        bitrate = int(rate) if rate else 500_000
    except ValueError:
        raise CanRigError(f"bus {spec!r}: bitrate {rate!r} is not a number") from None
    return interface, channel, bitrate


def open_bus(interface: str, channel: str, bitrate: int, **kw) -> can.BusABC:
    try:
        if interface in ("socketcan", "virtual"):
            return can.Bus(interface=interface, channel=channel, **kw)
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kw)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        hint = ""
        if interface == "socketcan":
            hint = (f" (does {channel} exist and is it up? `ip link add {channel} type vcan; "
                    f"ip link set up {channel}`, or run `make hil`, which makes one)")
        raise CanRigError(f"cannot open {interface}:{channel}: {exc}{hint}") from None


class VirtualController(threading.Thread):
    """The controller core as a node on a python-can bus, in this process (tests)."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(daemon=True)
        self.bus, self.vcu = bus, Vcu()
        self.running = True

    def stop(self) -> None:
        """End the thread (it finishes the frame in hand) and close its bus."""
        self.running = False
        self.join()
        self.bus.shutdown()

    def run(self) -> None:
        while self.running:
            msg = self.bus.recv(timeout=0.05)
            if msg is None or msg.is_extended_id or msg.is_error_frame:
                continue
            if msg.arbitration_id == SYNC_ID:
                for fid, data in self.vcu.task_10ms_batch():
                    self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            elif msg.arbitration_id not in VCU_IDS:
                self.vcu.rx_frame(msg.arbitration_id, bytes(msg.data))


class CanTransport:
    """The rig's side of a python-can bus in lockstep with one controller.

    `reply_timeout_s`: how long to wait for a live controller's answer to one step;
    `inject(step)`: extra frames to send each step (fault tests)."""

    def __init__(self, spec: str, out_dir: Path, attach: bool = False, inject=None,
                 reply_timeout_s: float = REPLY_TIMEOUT_S) -> None:
        self.interface, self.channel, self.bitrate = parse_bus(spec)
        self.reply_timeout_s = reply_timeout_s
        self.attach = attach
        self.down = False  # the controller is stopped (a fault, or it died): no replies awaited
        self.db = load_dbc()
        self.names = {m.frame_id: m.name for m in self.db.messages}
        self.stats = BusStats(self.bitrate, {m.frame_id: m.cycle_time for m in self.db.messages})
        self.proc: subprocess.Popen | None = None
        self.node: VirtualController | None = None
        self.inject = inject  # optional callable(step) -> frames to add (fault tests)
        self.bus = self.monitor = None
        self.loggers: list = []
        self._sync_step = -1
        # Log times: the run's start on the wall clock (ms) plus simulated time, so a BLF
        # header carries a real date and frame times stay those of the lockstep.
        self.log_t0 = int(time.time() * 1000) / 1000
        self._sent: dict[tuple[int, bytes], int] = {}  # the rig's frames not yet logged: Tx
        self.replies_seen = 0
        try:
            self.bus = open_bus(self.interface, self.channel, self.bitrate)
            self.monitor = open_bus(self.interface, self.channel, self.bitrate)
            if self.interface == "virtual":
                self._start_node()
            elif self.interface == "socketcan" and not attach:
                self.proc = start_controller(self.channel, "lockstep", self.reply_timeout_s)
        except BaseException:
            self.close()  # what was opened or started, before the error goes on
            raise
        # Connected: only now the frame logs (a failed open leaves no files).
        out_dir.mkdir(parents=True, exist_ok=True)
        self.log_paths = [out_dir / "frames.blf", out_dir / "frames.log"]
        self.loggers = [can.BLFWriter(str(self.log_paths[0])), can.CanutilsLogWriter(str(self.log_paths[1]), channel=self.channel)]

    def _start_node(self) -> None:
        self.node = VirtualController(open_bus("virtual", self.channel, self.bitrate, receive_own_messages=False))
        self.node.start()

    def _controller_dead(self) -> str | None:
        if self.proc is not None and self.proc.poll() is not None:
            return f"the controller process exited (code {self.proc.returncode})"
        if self.node is not None and not self.node.is_alive():
            return "the controller node's thread ended"
        return None

    def controller_down(self) -> None:
        """Stop the controller (a fault): the process is killed (SIGKILL, as a crash or
        a power loss would), the virtual node's thread ended. Steps go on without replies."""
        if self.node is not None:
            self.node.stop()
            self.node = None
        elif self.proc is not None:
            self.proc.kill()
            self.proc.communicate()
            self.proc = None
        elif not self.down:
            raise CanRigError(f"{self.interface}:{self.channel}: controller faults need a controller the rig "
                              "starts itself (socketcan without --attach, or virtual)")
        self.down = True

    reads_flags = False  # the controller's flags come in VCU_Status

    def fault_flags(self) -> None:
        """Over CAN the flags come in VCU_Status only (the rig's nodes decode it)."""
        return None

    def controller_reset(self) -> None:
        """A controller reset: stopped and started afresh."""
        self.controller_down()
        self.controller_up()

    def controller_up(self) -> None:
        """Start a fresh controller (vcu_init): a new process, or a new virtual node."""
        if self.interface == "virtual":
            self._start_node()
        else:
            self.proc = start_controller(self.channel, "lockstep", self.reply_timeout_s)
        self.down = False

    def exchange(self, step: int, frames: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
        send = self.bus.send
        if self.inject is not None:
            frames = frames + list(self.inject(step))
        try:
            sent = self._sent
            for fid, data in frames:
                send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                sent[fid, data] = sent.get((fid, data), 0) + 1
            sync = (step & 0xFFFF).to_bytes(2, "little")
            send(can.Message(arbitration_id=SYNC_ID, data=sync, is_extended_id=False))
            sent[SYNC_ID, sync] = sent.get((SYNC_ID, sync), 0) + 1
        except can.CanError as exc:
            raise CanRigError(f"send on {self.interface}:{self.channel} failed: {exc}") from None
        replies: list[tuple[int, bytes]] = []
        if self.down:
            self._drain_monitor()
            return replies
        deadline = time.monotonic() + self.reply_timeout_s
        next_check = 0.0
        while True:
            # Short slices; between them the controller's process is asked whether it is
            # still there. Only a live controller silent for reply_timeout_s is an error.
            msg = self.bus.recv(timeout=POLL_S)
            now = time.monotonic()
            if msg is None or now >= next_check:
                why = self._controller_dead()
                if why is not None:
                    self.down = True
                    raise ControllerLostError(f"step {step}: {why}; frame log and trace kept so far")
                if now >= deadline:
                    raise CanRigError(f"step {step}: no reply from the controller within {self.reply_timeout_s:g} s "
                                      f"although it runs (is it on {self.interface}:{self.channel}, in lockstep?)")
                next_check = now + POLL_S
            if msg is None:
                continue
            if msg.arbitration_id in VCU_IDS and not msg.is_extended_id:
                replies.append((msg.arbitration_id, bytes(msg.data)))
                if msg.arbitration_id == AUXCMD_ID:
                    break
        self.replies_seen += len(replies)
        self._drain_monitor()
        return replies

    def _drain_monitor(self) -> None:
        """Every frame seen on the interface, filed under its step (RIG_Sync k closes
        the rig's frames of step k; the controller's replies to it follow)."""
        while True:
            msg = self.monitor.recv(timeout=0.0)
            if msg is None:
                return
            fid = msg.arbitration_id
            if msg.is_error_frame:
                self.stats.error_frames += 1
                continue
            data = bytes(msg.data)
            if fid == SYNC_ID:
                seq = int.from_bytes(data[:2], "little")  # 16 bits on the wire: unwrap
                self._sync_step = seq if self._sync_step < 0 else self._sync_step + ((seq - self._sync_step) & 0xFFFF)
                step, order = self._sync_step, 0
            elif fid in VCU_IDS:
                step, order = self._sync_step, 1
            else:
                step, order = self._sync_step + 1, 0
            t = step * 0.01
            self.stats.add(t, order, fid, data)
            # Direction as the rig sees it: what it sent is Tx, everything else (the
            # controller, any other node) Rx. The kernel flags every local frame alike.
            n = self._sent.get((fid, data), 0)
            if n:
                if n == 1:
                    del self._sent[fid, data]
                else:
                    self._sent[fid, data] = n - 1
            msg.is_rx = n == 0
            msg.timestamp, msg.channel = self.log_t0 + t, self.channel  # the lockstep's time
            for log in self.loggers:
                log.on_message_received(msg)

    def statistics(self) -> dict:
        out = self.stats.result(self.names)
        out["log_files"] = [str(p) for p in self.log_paths]
        return out

    def close(self) -> str:
        """Stop everything; returns the controller's last words (its stop report)."""
        report = b""
        if self.node is not None:
            self.node.stop()
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.terminate()
            try:
                _, report = self.proc.communicate(timeout=self.reply_timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
        if self.monitor is not None:
            with contextlib.suppress(can.CanError):
                self._drain_monitor()
        for log in self.loggers:
            log.stop()
        for b in (self.bus, self.monitor):
            if b is not None:
                b.shutdown()
        return (report or b"").decode(errors="replace").strip()
