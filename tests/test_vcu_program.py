"""The controller program on Linux (firmware/vcu_c/port/linux): options and exit codes
of build/host/vcu, and its loop (vcu_main.c) linked with a scripted HAL
(tests/vcu_program_stub_hal.c), so that missed ticks, the receive budget, the stop
commands and the calibration check run on any host, SocketCAN or not. What needs a
real socket (interface down, floods and SO_RXQ_OVFL, SIGTERM on the bus) is checked
on vcan by `make hil` (pyhil/tools/hil.py, check "port")."""

from __future__ import annotations

import itertools
import os
import shutil
import socket
import subprocess
from pathlib import Path

import pytest

from pyhil.can.codec import FrameCodec
from pyhil.can.e2e import frame_checksum

ROOT = Path(__file__).resolve().parent.parent
VCU = ROOT / "build" / "host" / "vcu"
CORE_LIB = ROOT / "build" / "host" / "libvcu_core.a"
FW = ROOT / "firmware" / "vcu_c"
STUB = Path(__file__).resolve().parent / "vcu_program_stub_hal.c"
PTCMD, AUXCMD = 0x100, 0x101
BUDGET = 64  # RX_BUDGET in vcu_main.c

needs_program = pytest.mark.skipif(not VCU.is_file(), reason="build/host/vcu not built (make build)")


def run_vcu(*args: str, timeout: float = 10.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(VCU), *args], capture_output=True, text=True, timeout=timeout)


# --- the program itself: options and the exit codes this host can show -------------

@needs_program
@pytest.mark.parametrize("args", [(), ("--iface", "vcan0"), ("--clock", "realtime"),
                                  ("--iface", "vcan0", "--clock", "fast"), ("--bogus",)])
def test_bad_options_exit_2(args):
    r = run_vcu(*args)
    assert r.returncode == 2
    assert "usage: vcu" in r.stderr


@needs_program
def test_help_lists_every_exit_code():
    r = run_vcu("--help")
    assert r.returncode == 0
    for text in ("2 bad option", "3 interface missing or down", "4 socket error", "5 calibration rejected"):
        assert text in r.stdout


@needs_program
def test_missing_interface_exit_3():
    r = run_vcu("--iface", "nosuchcan9", "--clock", "realtime")
    assert r.returncode == 3
    assert "ip link add nosuchcan9 type vcan" in r.stderr


def _down_interface() -> str | None:
    for dev in sorted(Path("/sys/class/net").glob("*")):
        try:
            if int((dev / "flags").read_text(), 16) & 0x1 == 0:  # IFF_UP
                return dev.name
        except (OSError, ValueError):
            continue
    return None


@needs_program
def test_interface_down_exit_3():
    """bind() accepts a down interface (and then nothing arrives): the program must
    look at IFF_UP. Any down interface shows it, CAN or not: the check comes first."""
    dev = _down_interface()
    if dev is None:
        pytest.skip("no interface that is down on this host")
    r = run_vcu("--iface", dev, "--clock", "realtime")
    assert r.returncode == 3, r.stderr
    assert f"ip link set up {dev}" in r.stderr


def _have_pf_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except (OSError, AttributeError):
        return False


@needs_program
def test_up_interface_without_can():
    """lo is up but no CAN interface: no PF_CAN in the kernel is a socket error (4);
    with PF_CAN, bind() refuses a non-CAN interface (3)."""
    r = run_vcu("--iface", "lo", "--clock", "lockstep")
    assert r.returncode == (3 if _have_pf_can() else 4), r.stderr


# --- the loop with a scripted HAL ----------------------------------------------------

@pytest.fixture(scope="module")
def stub_vcu(tmp_path_factory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or not CORE_LIB.is_file():
        pytest.skip("needs a C compiler and build/host/libvcu_core.a (make build)")
    out = tmp_path_factory.mktemp("stub") / "vcu_stub"
    core = FW / "core"
    subprocess.run([cc, "-std=gnu99", "-O1", "-Wall", "-Wextra", "-Werror", "-Wconversion", "-Wsign-conversion",
                    f"-I{core}", f"-I{core / 'gen'}", f"-I{FW / 'port'}", f"-I{FW / 'port' / 'linux'}",
                    str(FW / "port" / "linux" / "vcu_main.c"), str(STUB), str(CORE_LIB), "-o", str(out)],
                   check=True)
    return out


class Drive:
    """Healthy frames for every input, one set per tick (the 20 ms ones too: a shorter
    cycle is fine). The accelerator is released for the first ticks, as the safety
    layer requires after start-up."""

    def __init__(self, speed_kmh: float = 20.0, acc_pct: float = 20.0, brk_pct: float = 0.0) -> None:
        self.codec = FrameCodec()
        self.speed, self.acc, self.brk = speed_kmh, acc_pct, brk_pct
        self.n = 0

    def tick(self) -> list[str]:
        rpm = int(self.speed * 30.45)
        frames = {
            "DRV_Pedal": {"acc_pedal_pml": self.acc if self.n >= 5 else 0.0, "brk_pedal_pml": self.brk},
            "CHS_Speed": {"veh_spd_c01kmh": self.speed},
            "TMC_Status": {"tm_spd_rpm": rpm}, "TMC_Limits": {"tm_trq_mot_max_dNm": 1300, "tm_trq_gen_max_dNm": 1300},
            "ISG_Status": {}, "ISG_Limits": {"isg_trq_mot_max_dNm": 600, "isg_trq_gen_max_dNm": 600},
            "ECU_Status": {}, "BMS_Status": {"soc_c01pct": 50.0, "pack_v_dV": 330},
            "BMS_Limits": {"p_dis_max_hW": 100, "p_chg_max_hW": 60},
        }
        self.n += 1
        out = []
        for name, sig in frames.items():
            fid, data = self.codec.encode(name, sig)
            out.append(f"{fid:X}:{data.hex()}")
        return out


class Run:
    def __init__(self, proc: subprocess.CompletedProcess) -> None:
        self.code, self.stderr = proc.returncode, proc.stderr
        self.tx: list[tuple[int, int, bytes]] = []  # (tick, id, data)
        self.missed: dict[int, int] = {}
        self.taken: dict[int, int] = {}
        tick = -1
        for line in proc.stdout.splitlines():
            w = line.split()
            if w[0] == "tick":
                tick = int(w[1])
                self.missed[tick] = int(w[3])
            elif w[0] == "taken":
                self.taken[int(w[1])] = int(w[2])
            elif w[0] == "tx":
                self.tx.append((tick, int(w[1], 16), bytes.fromhex(w[2])))
        stats = [ln for ln in proc.stderr.splitlines() if "vcu: stats" in ln]
        self.stats = {k: int(v) for k, v in (x.split("=") for x in stats[-1].split() if "=" in x)} if stats else {}

    def sent(self, fid: int) -> list[tuple[int, bytes]]:
        return [(t, d) for t, i, d in self.tx if i == fid]


def run_stub(stub: Path, tmp_path: Path, lines: list[str], timeout: float = 20.0, **env: str) -> Run:
    script = tmp_path / "script.txt"
    script.write_text("\n".join(lines) + "\n")
    proc = subprocess.run([str(stub), "--iface", "stub0", "--clock", "realtime", "--quiet"], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "VCU_STUB_SCRIPT": str(script), **env})
    return Run(proc)


def work_mode(codec: FrameCodec, data: bytes) -> int:
    return int(codec.decode(AUXCMD, data)["work_mode"])


def test_missed_ticks_age_the_rx_timeouts(stub_vcu, tmp_path):
    """An overrun of 5 periods with no frames is 60 ms without TMC_Status and BMS_Status
    (timeouts 30 and 60 ms): the task right after it must be in safe stop. Before the
    fix the loop dropped hal_tick_wait's count and the core saw 10 ms."""
    d = Drive()
    lines = [" ".join(["0", *d.tick()]) for _ in range(40)] + ["5"] + [" ".join(["0", *d.tick()]) for _ in range(5)]
    r = run_stub(stub_vcu, tmp_path, lines)
    assert r.code == 0, r.stderr
    aux = dict(r.sent(AUXCMD))
    assert work_mode(d.codec, aux[39]) != 0  # driving before the overrun
    assert work_mode(d.codec, aux[40]) == 0  # safe on the first task after it
    assert r.missed[40] == 5


def test_missed_tick_shorter_than_timeout_keeps_running(stub_vcu, tmp_path):
    """One missed period (20 ms since the last frames) is within every timeout."""
    d = Drive()
    lines = [" ".join(["0", *d.tick()]) for _ in range(40)] + ["1"] + [" ".join(["0", *d.tick()]) for _ in range(5)]
    r = run_stub(stub_vcu, tmp_path, lines)
    aux = dict(r.sent(AUXCMD))
    assert work_mode(d.codec, aux[40]) != 0


def test_receive_budget_defers_a_flood(stub_vcu, tmp_path):
    """200 frames at once: 64 per tick, the rest in the following ticks (deferred),
    every one of them seen by the core (bad checksums counted), and the task runs
    every tick."""
    d = Drive()
    lines = [" ".join(["0", *d.tick()]) for _ in range(20)] + ["0 flood:200"] + ["0"] * 6
    r = run_stub(stub_vcu, tmp_path, lines)
    assert r.code == 0, r.stderr
    assert max(r.taken.values()) == BUDGET
    assert [r.taken[t] for t in range(20, 24)] == [64, 64, 64, 8]
    assert r.stats["rx_deferred"] == 3
    assert r.stats["rx_bad_e2e"] == 200
    assert r.stats["steps"] == len(lines)
    assert len(r.sent(PTCMD)) == len(lines) + 1  # one per task, plus the stop command


def test_endless_flood_does_not_starve_the_task(stub_vcu, tmp_path):
    """Frames without end: before the budget, the receive loop never returned."""
    lines = ["0 flood:-1"] + ["0"] * 30
    r = run_stub(stub_vcu, tmp_path, lines, timeout=10.0)
    assert r.code == 0, r.stderr
    assert r.stats["steps"] == 31
    assert r.stats["rx_deferred"] == 31
    assert set(r.taken.values()) == {BUDGET}


def check_sealed(fid: int, data: bytes) -> int:
    assert data[-1] == frame_checksum(fid, data), f"checksum of {fid:#x}"
    return data[-2] >> 4


def test_sigterm_sends_safe_ptcmd_and_auxcmd(stub_vcu, tmp_path):
    """Stopping: the last PtCmd and AuxCmd are safe, sealed, and continue the alive
    counters; AuxCmd keeps the energy mode and asks no engine speed. Before the fix
    only a PtCmd was sent, with the counter of the previous one, and AuxCmd kept the
    last work mode."""
    d = Drive()
    lines = [" ".join(["0", *d.tick()]) for _ in range(60)] + [" ".join(["0", "term", *d.tick()])]
    r = run_stub(stub_vcu, tmp_path, lines)
    assert r.code == 0 and "stopped by SIGTERM" in r.stderr, r.stderr
    for fid in (PTCMD, AUXCMD):
        frames = r.sent(fid)
        counters = [check_sealed(fid, data) for _, data in frames]
        assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), f"{fid:#x} counters {counters}"
    pt_last = d.codec.decode(PTCMD, r.sent(PTCMD)[-1][1])
    assert all(pt_last[k] == 0 for k in ("tm_trq_req_dNm", "isg_trq_req_dNm", "eng_trq_req_dNm", "eng_on_req",
                                         "clutch_req"))
    before = d.codec.decode(AUXCMD, r.sent(AUXCMD)[-2][1])
    last = d.codec.decode(AUXCMD, r.sent(AUXCMD)[-1][1])
    assert before["work_mode"] != 0 and last["work_mode"] == 0
    assert last["energy_mode"] == before["energy_mode"]
    assert last["eng_spd_req_rpm"] == 0 and last["series_sub"] == 0
    assert r.sent(AUXCMD)[-1][0] == r.sent(PTCMD)[-1][0] == 60  # sent after the last task, once each
    assert len(r.sent(PTCMD)) == len(r.sent(AUXCMD)) == 61


def _stop_brake(stub_vcu, tmp_path, speed_kmh: float, brk_pct: float) -> tuple[float, float]:
    d = Drive(speed_kmh=speed_kmh, acc_pct=0.0, brk_pct=brk_pct)
    lines = [" ".join(["0", *d.tick()]) for _ in range(40)]
    r = run_stub(stub_vcu, tmp_path, lines)
    aux = [d.codec.decode(AUXCMD, data) for _, data in r.sent(AUXCMD)]
    assert len(aux) == len(lines) + 1 and aux[-1]["work_mode"] == 0  # the stop command is the last
    return aux[-2]["brk_fric_req_daNm"], aux[-1]["brk_fric_req_daNm"]


def test_stop_brake_at_standstill_holds_the_request(stub_vcu, tmp_path):
    last, stop = _stop_brake(stub_vcu, tmp_path, speed_kmh=0.0, brk_pct=30.0)
    assert last > 0 and stop == last


def test_stop_brake_while_regenerating_takes_over_the_regen_share(stub_vcu, tmp_path):
    """Braking at 30 km/h blends regeneration and friction; the stop command removes
    the regenerative torque, so friction must carry the whole demand (more than the
    last friction request), as the core's own safe stop does."""
    last, stop = _stop_brake(stub_vcu, tmp_path, speed_kmh=30.0, brk_pct=30.0)
    _, standstill = _stop_brake(stub_vcu, tmp_path, speed_kmh=0.0, brk_pct=30.0)
    assert stop > last
    assert stop == standstill  # the pedal's whole demand, whatever the speed


def test_stop_brake_released_pedal_does_not_brake(stub_vcu, tmp_path):
    """A moving bus is not braked unasked when the controller stops."""
    last, stop = _stop_brake(stub_vcu, tmp_path, speed_kmh=30.0, brk_pct=0.0)
    assert last == 0 and stop == 0


def test_bad_calibration_exit_5_naming_the_rule(stub_vcu, tmp_path):
    r = run_stub(stub_vcu, tmp_path, ["0"], VCU_STUB_CALIB="bad")
    assert r.code == 5
    assert "calibration rejected (50 <= eta_elec_pct <= 100)" in r.stderr
    assert not r.tx  # nothing sent: the bus is not touched


def test_interface_gone_exit_4(stub_vcu, tmp_path):
    d = Drive()
    lines = [" ".join(["0", *d.tick()]) for _ in range(10)] + ["0 gone"] + ["0"] * 5
    r = run_stub(stub_vcu, tmp_path, lines)
    assert r.code == 4, r.stderr
    assert "gone" in r.stderr and r.stats["steps"] == 10
