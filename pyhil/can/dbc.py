"""Loading the CAN database with clear errors, and the project's frame conventions."""

from __future__ import annotations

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

COUNTER = "alive_counter"
CHECKSUM = "checksum"


class DbcError(UserError):
    """The DBC cannot be used; the message says which file and what to fix."""


def load_dbc(path: Path | str = DEFAULT_DBC) -> Database:
    path = Path(path)
    if not path.is_file():
        raise DbcError(f"{path}: DBC file not found")
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises several types for bad syntax
        raise DbcError(f"{path}: cannot parse DBC: {exc}") from None
    assert isinstance(db, Database)
    for msg in db.messages:
        check_message(path, msg)
    return db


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
            raise DbcError(
                f"{where}: {COUNTER} must be the high 4 bits of the byte before the checksum"
            )
    if msg.cycle_time is None or msg.cycle_time <= 0:
        raise DbcError(f"{where}: GenMsgCycleTime missing: every message here is periodic")
