"""Encoding and decoding the rig's frames with cantools, from the one DBC.

`FrameCodec.encode` takes physical values and returns a sealed payload (alive counter
and checksum filled in for protected messages); `decode` returns physical values.
"""

from __future__ import annotations

from pathlib import Path

from cantools.database.can import Database

from pyhil.can.dbc import CHECKSUM, COUNTER, DEFAULT_DBC, is_e2e, load_dbc
from pyhil.can.e2e import seal


class FrameCodec:
    def __init__(self, db: Database | None = None, dbc: Path | str = DEFAULT_DBC) -> None:
        self.db = db if db is not None else load_dbc(dbc)
        self._counters: dict[int, int] = {}
        self._by_name = {m.name: m for m in self.db.messages}
        self._e2e = {m.frame_id: is_e2e(m) for m in self.db.messages}

    def message(self, name: str):
        return self._by_name[name]

    def encode(self, name: str, signals: dict[str, float], counter: int | None = None) -> tuple[int, bytes]:
        msg = self._by_name[name]
        values = {s.name: 0 for s in msg.signals}
        values.update(signals)
        payload = bytearray(msg.encode(values, strict=False, padding=False))
        if self._e2e[msg.frame_id]:
            if counter is None:
                counter = self._counters.get(msg.frame_id, 0)
                self._counters[msg.frame_id] = (counter + 1) & 0x0F
            seal(msg.frame_id, payload, counter)
        return msg.frame_id, bytes(payload)

    def decode(self, frame_id: int, data: bytes) -> dict[str, float]:
        msg = self.db.get_message_by_frame_id(frame_id)
        out = msg.decode(data, decode_choices=False, scaling=True)
        out.pop(COUNTER, None)
        out.pop(CHECKSUM, None)
        return dict(out)
