"""Loading the CAN database with clear errors, and the project's frame conventions."""

from __future__ import annotations

import re
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from pyhil.errors import UserError
from pyhil.resources import dbc_path

DEFAULT_DBC = dbc_path()  # package data: the one copy of the DBC

# The identifiers the rig's code names (a test checks them against the DBC).
SYNC_ID = 0x050  # RIG_Sync
PTCMD_ID, AUXCMD_ID, STATUS_ID = 0x100, 0x101, 0x300  # VCU_PtCmd, VCU_AuxCmd, VCU_Status
VCU_IDS = frozenset((PTCMD_ID, AUXCMD_ID, STATUS_ID))  # what the rig takes from the controller
FIXED_IDS = {"RIG_Sync": SYNC_ID, "VCU_PtCmd": PTCMD_ID, "VCU_AuxCmd": AUXCMD_ID, "VCU_Status": STATUS_ID}

COUNTER = "alive_counter"
CHECKSUM = "checksum"


# What the controller's core and the rig use, by name: a DBC may add messages and
# signals and change layouts, scalings and most identifiers (`make gen` follows), but one
# without these would make `make gen` write C that does not compile against the core and
# the rig fail mid-run. The E2E-protected messages must stay protected: the core's frame
# check reads the protection from the generated table, so dropping it would silently
# weaken the check. tests/test_dbc.py checks that every name here is used by the code.
REQUIRED: dict[str, tuple[str, ...]] = {
    "RIG_Sync": (),
    "VCU_PtCmd": ("tm_trq_req_dNm", "isg_trq_req_dNm", "eng_trq_req_dNm", "eng_on_req", "clutch_req"),
    "VCU_AuxCmd": ("brk_fric_req_daNm", "eng_spd_req_rpm", "energy_mode", "work_mode", "series_sub"),
    "DRV_Pedal": ("acc_pedal_pml", "brk_pedal_pml", "charge_event"),
    "CHS_Speed": ("veh_spd_c01kmh",),
    "TMC_Status": ("tm_spd_rpm", "tm_trq_act_dNm", "tm_fault"),
    "TMC_Limits": ("tm_trq_mot_max_dNm", "tm_trq_gen_max_dNm"),
    "ISG_Status": ("isg_spd_rpm", "isg_trq_act_dNm", "isg_fault"),
    "ISG_Limits": ("isg_trq_mot_max_dNm", "isg_trq_gen_max_dNm"),
    "ECU_Status": ("eng_spd_rpm", "eng_trq_act_dNm", "eng_running"),
    "BMS_Status": ("soc_c01pct", "pack_v_dV", "pack_i_dA"),
    "BMS_Limits": ("p_dis_max_hW", "p_chg_max_hW"),
    "VCU_Status": ("soc_used_c01pct", "fault_flags", "td_Nm"),
    "VCU_Diag": ("rx_unknown_frames", "rx_bad_length_frames", "rx_bad_e2e_frames", "safety_clamps"),
}
REQUIRED_E2E = frozenset(REQUIRED) - {"RIG_Sync", "VCU_Status", "VCU_Diag"}


class DbcError(UserError):
    """The DBC cannot be used; the message says which file and what to fix."""


def load_dbc(path: Path | str = DEFAULT_DBC) -> Database:
    path = Path(path)
    if not path.is_file():
        raise DbcError(f"{path}: DBC file not found")
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises several types for bad syntax
        raise DbcError(f"{path}: cannot parse DBC: {_explain(path, exc)}") from None
    assert isinstance(db, Database)
    for msg in db.messages:
        check_message(path, msg)
    check_required(path, db)
    return db


def _explain(path: Path, exc: Exception) -> str:
    """cantools' message, with where and what to do for what a hand edit leaves behind:
    VAL_ tables of a signal that was removed or renamed."""
    text = str(exc).strip().strip('"')
    stale = re.findall(r"VAL_ (\d+) (\w+)", text) if "unused VAL_" in text else []
    if not stale:
        return text
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    where = []
    for frame_id, sig in stale:
        at = [i + 1 for i, ln in enumerate(lines) if re.match(rf"\s*VAL_\s+{frame_id}\s+{sig}\b", ln)]
        where.append(f"line {at[0]}: VAL_ {frame_id} {sig}" if at else f"VAL_ {frame_id} {sig}")
    return (f"value tables for signals that message does not have ({'; '.join(where)}): the signal was "
            "removed or renamed; delete its VAL_ line, or restore the signal")


def check_required(path: Path, db: Database) -> None:
    """The messages and signals the core and the rig use are there (REQUIRED)."""
    have = {m.name: m for m in db.messages}
    fix = "restore it, or change the code that uses it (docs/architecture.md, Changing things)"
    for name, signals in REQUIRED.items():
        msg = have.get(name)
        if msg is None:
            raise DbcError(f"{path}: message {name} missing: the controller and the rig use it; {fix}")
        names = {s.name for s in msg.signals}
        for sig in signals:
            if sig not in names:
                raise DbcError(
                    f"{path}: message {name}: signal {sig} missing: the controller and the rig use it; {fix}"
                )
        if name in REQUIRED_E2E and not is_e2e(msg):
            raise DbcError(f"{path}: message {name}: must keep its {COUNTER} and {CHECKSUM} (E2E protection)")
    for name, fid in FIXED_IDS.items():
        if have[name].frame_id != fid:
            raise DbcError(
                f"{path}: message {name}: the rig expects identifier 0x{fid:03X}, not 0x{have[name].frame_id:03X}"
            )
    ids: dict[int, str] = {}
    for msg in db.messages:
        if msg.frame_id in ids:
            raise DbcError(
                f"{path}: messages {ids[msg.frame_id]} and {msg.name} share identifier 0x{msg.frame_id:03X}"
            )
        ids[msg.frame_id] = msg.name


def is_e2e(msg: Message) -> bool:
    names = {s.name for s in msg.signals}
    return COUNTER in names and CHECKSUM in names


def check_message(path: Path, msg: Message) -> None:
    """The rules the firmware codec generator and the rig rely on."""
    where = f"{path}: message {msg.name} (0x{msg.frame_id:03X})"
    if msg.is_extended_frame or msg.frame_id > 0x7FF:
        raise DbcError(f"{where}: only 11-bit identifiers are used on this bus")
    if not 1 <= msg.length <= 8:
        raise DbcError(f"{where}: classic CAN frames carry 1 to 8 bytes")
    for sig in msg.signals:
        if sig.byte_order != "little_endian":
            raise DbcError(f"{where}: signal {sig.name}: only Intel (little-endian) byte order")
        if sig.length > 32 or (sig.is_signed and sig.length > 31):
            raise DbcError(f"{where}: signal {sig.name}: at most 32 bits (31 signed)")
        if sig.is_float or sig.is_multiplexer or sig.multiplexer_ids:
            raise DbcError(f"{where}: signal {sig.name}: float and multiplexed signals unsupported")
        if not sig.name.isidentifier():
            raise DbcError(f"{where}: signal {sig.name}: name must be a C identifier")
    names = {s.name for s in msg.signals}
    if (COUNTER in names) != (CHECKSUM in names):
        raise DbcError(f"{where}: {COUNTER} and {CHECKSUM} go together")
    if is_e2e(msg):
        chk = msg.get_signal_by_name(CHECKSUM)
        cnt = msg.get_signal_by_name(COUNTER)
        if chk.start != 8 * (msg.length - 1) or chk.length != 8:
            raise DbcError(f"{where}: {CHECKSUM} must be the whole last byte")
        if cnt.length != 4 or cnt.start != 8 * (msg.length - 2) + 4:
            raise DbcError(f"{where}: {COUNTER} must be the high 4 bits of the byte before the checksum")
    if msg.cycle_time is None or msg.cycle_time <= 0:
        raise DbcError(f"{where}: GenMsgCycleTime missing: every message here is periodic")
