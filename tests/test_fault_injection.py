"""[[fault]] tables: refused with one clear line when wrong; each kind does to the
frames exactly what docs/faults.md says (checked with cantools and the CRC, not with
the injector's own helpers)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pyhil.can.codec import FrameCodec
from pyhil.can.dbc import load_dbc
from pyhil.can.e2e import frame_checksum
from pyhil.errors import UserError
from pyhil.rig.faultinject import (
    CONTROLLER_DOWN,
    CONTROLLER_RESET,
    CONTROLLER_UP,
    RIG_DOWN,
    RIG_UP,
    FaultInjector,
)
from pyhil.rig.faultspec import parse_fault
from pyhil.rig.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
DB = load_dbc()
BASE = '[cycle]\nname = "ccbc"\nduration_s = 60\n[battery]\nsoc_initial_pct = 50\n[run]\nbus = "sim"\n'


def write(tmp_path, text: str) -> Path:
    p = tmp_path / "f.toml"
    p.write_text(BASE + text)
    return p


@pytest.mark.parametrize("fault, needle", [
    ('kind = "fire"\ntarget = "TMC"\nstart_s = 1', "field 'fault[0].kind' = 'fire': one of loss, delay"),
    ('target = "TMC"\nstart_s = 1', "missing field 'fault[0].kind'"),
    ('kind = "loss"\nstart_s = 1', "missing field 'fault[0].target'"),
    ('kind = "loss"\ntarget = "TMC_Stat"\nstart_s = 1', "field 'fault[0].target' = 'TMC_Stat'"),
    ('kind = "loss"\ntarget = "VCU_PtCmd"\nstart_s = 1', "a message or a node the rig sends"),
    ('kind = "loss"\ntarget = "TMC"', "missing field 'fault[0].start_s'"),
    ('kind = "loss"\ntarget = "TMC"\nstart_s = 99', "'fault[0].start_s' = 99 outside the run [0, 60)"),
    ('kind = "loss"\ntarget = "TMC"\nstart_s = 1\nduration_s = -1', "'fault[0].duration_s' = -1 must be positive"),
    ('kind = "loss"\ntarget = "TMC"\nstart_s = 1\ndelay_ms = 5', "unknown field 'fault[0].delay_ms' for kind 'loss'"),
    ('kind = "delay"\ntarget = "TMC"\nstart_s = 1', "missing field 'fault[0].delay_ms' for kind 'delay'"),
    ('kind = "delay"\ntarget = "TMC"\nstart_s = 1\ndelay_ms = 5\njitter_ms = 8', "jitter_ms (8) larger than delay_ms"),
    ('kind = "delay"\ntarget = "TMC"\nstart_s = 1\ndelay_ms = "5"', "'fault[0].delay_ms' has the wrong type (str)"),
    ('kind = "counter_jump"\ntarget = "TMC"\nstart_s = 1\nstep = 1', "'fault[0].step' = 1 outside [2, 15]"),
    ('kind = "dlc"\ntarget = "DRV_Pedal"\nstart_s = 1\ndlc = 5', "'fault[0].dlc' = 5: that is the DBC length"),
    ('kind = "value"\ntarget = "TMC"\nstart_s = 1\nsignal = "tm_fault"\nraw = 1', "'fault[0].target' = 'TMC': a message"),
    ('kind = "value"\ntarget = "DRV_Pedal"\nstart_s = 1\nsignal = "acc"\nraw = 1', "'acc': not a signal of DRV_Pedal"),
    ('kind = "value"\ntarget = "DRV_Pedal"\nstart_s = 1\nsignal = "acc_pedal_pml"', "exactly one of 'value', 'offset'"),
    ('kind = "value"\ntarget = "DRV_Pedal"\nstart_s = 1\nsignal = "acc_pedal_pml"\nraw = 1024',
     "raw 1024 does not fit signal acc_pedal_pml (10 bits, raw 0..1023)"),
    ('kind = "value"\ntarget = "DRV_Pedal"\nstart_s = 1\nsignal = "alive_counter"\nraw = 1', "not a signal of"),
    ('kind = "controller_stop"\nstart_s = 1\nduration_s = 2', "controller_stop is permanent"),
    ('kind = "controller_restart"\ntarget = "TMC"\nstart_s = 1', "acts on 'VCU'"),
    ('kind = "rig_restart"\nstart_s = 1', "missing field 'fault[0].duration_s'"),
    ('kind = "silence"\ntarget = "TMC"\nstart_s = 1\n[fault.expect]\ndetect_flags = ["TM_GONE"]\ndetect_within_ms = 4',
     "'TM_GONE' is not a fault flag"),
    ('kind = "silence"\ntarget = "TMC"\nstart_s = 1\n[fault.expect]\ndetect_flags = ["TM_LOST"]',
     "detect_flags needs detect_within_ms"),
    ('kind = "silence"\ntarget = "TMC"\nstart_s = 1\n[fault.expect]\nsoon = true', "unknown field 'fault[0].expect.soon'"),
    ('kind = "silence"\ntarget = "TMC"\nstart_s = 1\n[fault.expect]\nreaction = "panic"', "one of safe_stop"),
    ('kind = "silence"\ntarget = "TMC"\nstart_s = 1\n[fault.expect]\ntolerated = true\ndetect_flags = ["TM_LOST"]\n'
     'detect_within_ms = 40', "a tolerated fault sets no flags"),
])
def test_bad_fault_tables_name_file_and_field(tmp_path, fault, needle):
    p = write(tmp_path, "[[fault]]\n" + fault + "\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert str(exc.value).startswith(f"{p}: ") and needle in str(exc.value)


def test_bad_scenario_windows_and_lift_offs(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text('[cycle]\nname = "ccbc"\nstart_s = 40\n[battery]\nsoc_initial_pct = 50\n')
    with pytest.raises(ScenarioError, match=r"cycle\.start_s. = 40: the cycle there begins at 15\.0 km/h.*pick a stop"):
        load_scenario(p)
    p.write_text(BASE + '[driver]\nrelease_at_s = ["soon"]\n')
    with pytest.raises(ScenarioError, match=r"driver\.release_at_s"):
        load_scenario(p)


def test_cycle_window_starts_at_a_stop():
    sc = load_scenario(ROOT / "scenarios" / "faults" / "crc.toml")
    assert sc.cycle.time_s[0] == 0.0 and sc.cycle.speed_kmh[0] <= 2.0
    assert sc.cycle.duration_s == 78 and sc.cycle.speed_kmh.max() == 60.0


def test_cli_refuses_a_bad_fault_table_in_one_line(tmp_path):
    p = write(tmp_path, '[[fault]]\nkind = "loss"\ntarget = "TMC"\nstart_s = "x"\n')
    for cmd in (["run", str(p), "--out", str(tmp_path / "o")], ["faults", str(p)]):
        r = subprocess.run([sys.executable, "-m", "pyhil", *cmd], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1 and "fault[0].start_s" in r.stderr and str(p) in r.stderr


def test_faults_need_a_bus(tmp_path):
    from pyhil.rig.runner import Loop

    with pytest.raises(UserError, match="run it on a bus"):
        Loop(load_scenario(ROOT / "scenarios" / "faults" / "crc.toml"), "ideal")


# -- the kinds, on frames the rig's codec makes ------------------------------------

def spec(text: str, i: int = 0):
    import tomllib

    return parse_fault(i, tomllib.loads(text), DB, 100.0)


class Nodes:
    """Sends DRV_Pedal, TMC_Status and (every other slot) BMS_Status, counters advancing."""

    def __init__(self) -> None:
        self.codec = FrameCodec(DB)

    def block(self, k: int) -> list[tuple[int, bytes]]:
        out = [self.codec.encode("DRV_Pedal", {"acc_pedal_pml": 30.0}),
               self.codec.encode("TMC_Status", {"tm_spd_rpm": 1000 + k})]
        if k % 2 == 0:
            out.append(self.codec.encode("BMS_Status", {"soc_c01pct": 50.0, "pack_v_dV": 330}))
        return out


def run(text: str, slots: int = 12) -> tuple[list, list]:
    """(sent, delivered) per slot; the fault from slot 2 to slot 8."""
    inj = FaultInjector([spec(text)], DB)
    nodes = Nodes()
    sent, got = [], []
    for k in range(slots):
        b = nodes.block(k)
        sent.append(b)
        got.append(inj.frames(k, list(b)))
    return sent, got


def delivered(text: str) -> list:
    return run(text)[1]


def ids(block, fid):
    return [d for f, d in block if f == fid]


def counter(data: bytes) -> int:
    return data[-2] >> 4


def authentic(fid: int, data: bytes) -> bool:
    return data[-1] == frame_checksum(fid, data)


W = 'start_s = 0.02\nduration_s = 0.06\n'  # slots 2..7


def test_loss_single_burst_every_n_and_node_silence():
    got = delivered('kind = "loss"\ntarget = "TMC_Status"\ncount = 1\n' + W)
    assert [len(ids(b, 0x200)) for b in got] == [1, 1, 0] + [1] * 9
    got = delivered('kind = "loss"\ntarget = "TMC_Status"\n' + W)
    assert [len(ids(b, 0x200)) for b in got] == [1, 1] + [0] * 6 + [1] * 4
    got = delivered('kind = "loss"\ntarget = "TMC_Status"\nevery_n = 3\n' + W)
    assert [len(ids(b, 0x200)) for b in got] == [1, 1, 0, 1, 1, 0, 1, 1, 1, 1, 1, 1]
    got = delivered('kind = "silence"\ntarget = "BMS"\nstart_s = 0.02\n')
    assert all(not ids(b, 0x230) for b in got[2:]) and ids(got[0], 0x230)
    assert all(len(ids(b, 0x110)) == 1 for b in got), "other nodes untouched"


def test_delay_moves_frames_by_whole_tasks_and_jitter_is_seeded():
    sent, got = run('kind = "delay"\ntarget = "TMC_Status"\ndelay_ms = 20\n' + W)
    assert [ids(b, 0x200) for b in got[4:8]] == [ids(b, 0x200) for b in sent[2:6]], "two slots late"
    assert [len(ids(b, 0x200)) for b in got] == [1, 1, 0, 0, 1, 1, 1, 1, 2, 2, 1, 1], "the backlog after the end"
    a = run('kind = "delay"\ntarget = "TMC_Status"\ndelay_ms = 15\njitter_ms = 15\nseed = 4\n' + W)[1]
    b = run('kind = "delay"\ntarget = "TMC_Status"\ndelay_ms = 15\njitter_ms = 15\nseed = 4\n' + W)[1]
    assert a == b, "the same seed, the same run"
    delivered = [d for blk in a for d in ids(blk, 0x200)]
    assert sorted(delivered) == sorted(d for blk in sent for d in ids(blk, 0x200)), "none lost, none made up"
    assert [counter(d) for d in delivered] != sorted(counter(d) for d in delivered), "jitter reorders"


def test_duplicate_and_reorder():
    got = delivered('kind = "duplicate"\ntarget = "TMC_Status"\n' + W)
    assert [len(ids(b, 0x200)) for b in got] == [1, 1] + [2] * 6 + [1] * 4
    assert ids(got[3], 0x200)[0] == ids(got[3], 0x200)[1]
    got = delivered('kind = "reorder"\ntarget = "TMC_Status"\n' + W)
    seq = [counter(d) for b in got for d in ids(b, 0x200)]
    assert seq == [0, 1, 3, 2, 5, 4, 7, 6, 8, 9, 10, 11]


def test_counter_faults_keep_the_checksum_right():
    got = delivered('kind = "counter_freeze"\ntarget = "TMC_Status"\n' + W)
    tm = [ids(b, 0x200)[0] for b in got]
    assert [counter(d) for d in tm] == [0, 1, 2, 2, 2, 2, 2, 2, 8, 9, 10, 11]
    assert all(authentic(0x200, d) for d in tm)
    got = delivered('kind = "counter_jump"\ntarget = "TMC_Status"\nstep = 5\n' + W)
    tm = [ids(b, 0x200)[0] for b in got]
    assert [counter(d) for d in tm] == [0, 1, 2, 7, 12, 1, 6, 11, 8, 9, 10, 11]
    assert all(authentic(0x200, d) for d in tm)
    codec = FrameCodec(DB)
    assert codec.decode(0x200, tm[4])["tm_spd_rpm"] == 1004, "content untouched"


def test_crc_and_dlc():
    sent, got = run('kind = "crc"\ntarget = "DRV_Pedal"\n' + W)
    ped = [ids(b, 0x110)[0] for b in got]
    assert [authentic(0x110, d) for d in ped] == [True, True] + [False] * 6 + [True] * 4
    assert all(a[:-1] == b[:-1] for a, b in zip(ped, (ids(b, 0x110)[0] for b in sent), strict=True))
    sent, got = run('kind = "dlc"\ntarget = "DRV_Pedal"\n' + W)
    assert [len(ids(b, 0x110)[0]) for b in got] == [5, 5] + [4] * 6 + [5] * 4
    sent, got = run('kind = "dlc"\ntarget = "DRV_Pedal"\ndlc = 8\n' + W)
    assert len(ids(got[3], 0x110)[0]) == 8 and ids(got[3], 0x110)[0][5:] == bytes(3)


def test_value_raw_physical_and_offset_are_sealed_frames():
    codec = FrameCodec(DB)
    sent, got = run('kind = "value"\ntarget = "DRV_Pedal"\nsignal = "acc_pedal_pml"\nraw = 1023\n' + W)
    d = ids(got[3], 0x110)[0]
    assert authentic(0x110, d) and counter(d) == counter(ids(sent[3], 0x110)[0])
    assert DB.get_message_by_name("DRV_Pedal").decode(d, scaling=False, decode_choices=False)["acc_pedal_pml"] == 1023
    sent, got = run('kind = "value"\ntarget = "DRV_Pedal"\nsignal = "brk_pedal_pml"\nvalue = 20.0\n' + W)
    v = codec.decode(0x110, ids(got[3], 0x110)[0])
    assert v["brk_pedal_pml"] == 20.0 and v["acc_pedal_pml"] == 30.0
    sent, got = run('kind = "value"\ntarget = "BMS_Status"\nsignal = "soc_c01pct"\noffset = 5.0\n' + W)
    assert codec.decode(0x230, ids(got[4], 0x230)[0])["soc_c01pct"] == pytest.approx(55.0)
    assert codec.decode(0x230, ids(got[8], 0x230)[0])["soc_c01pct"] == pytest.approx(50.0), "ended"
    sent, got = run('kind = "value"\ntarget = "TMC_Status"\nsignal = "tm_spd_rpm"\noffset = -3000\n' + W)
    assert codec.decode(0x200, ids(got[3], 0x200)[0])["tm_spd_rpm"] == 1003 - 3000, "signed"


def test_controller_and_rig_events():
    inj = FaultInjector([spec('kind = "controller_restart"\nstart_s = 1.0'),
                         spec('kind = "controller_restart"\nstart_s = 2.0\nduration_s = 0.3', 1),
                         spec('kind = "controller_stop"\nstart_s = 5.0', 2),
                         spec('kind = "rig_restart"\nstart_s = 3.0\nduration_s = 0.5', 3)], DB)
    events = {k: inj.events(k) for k in range(1000) if inj.events(k)}
    assert events == {100: [CONTROLLER_RESET], 200: [CONTROLLER_DOWN], 230: [CONTROLLER_UP],
                      300: [RIG_DOWN], 350: [RIG_UP], 500: [CONTROLLER_DOWN]}


def test_every_kind_field_and_rule_documented():
    from pyhil.rig.faultspec import EXPECT, KINDS

    doc = (ROOT / "docs" / "faults.md").read_text()
    section = doc[doc.index("## Fault injection from scenarios"):]
    rules = ("R1_brake", "R2_friction", "R3_regen_direction", "R4_clutch_speed", "R4_engine_speed",
             "R5_accelerator_range", "R5_driver_release", "R6_tm_limit", "R6_isg_limit", "R6_engine_limit",
             "R7_battery_power")
    params = {p for kind in KINDS.values() for p in kind}
    missing = [x for x in (*KINDS, *EXPECT, *params, *rules) if f"`{x}`" not in section]
    assert not missing
    for p in sorted((ROOT / "scenarios" / "faults").glob("*.toml")):
        assert f"`{p.stem}`" in section, p.name
