"""The bus logs of a CAN run: frames.blf (Vector's binary logging format, which CANoe
and python-can read) and frames.log (candump -l text).

Frames come in batches (one step's sent or received frames, all stamped with the
step's simulated time) and are written in chunks, packed with numpy: python-can's
BLFWriter builds a Message and several structs per frame, which under emulation (the
QEMU VM of `make hil`) cost a third of the lockstep's time. The BLF layout written here
is the one python-can's reader and writer use (can/io/blf.py): a 144-byte file header,
then LOG_CONTAINER objects of zlib-compressed CAN_MESSAGE and CAN_ERROR_EXT objects with
nanosecond times relative to the header's start time.

Times: `t0` (the run's start on the wall clock, whole milliseconds, as the BLF header
holds it) plus the simulated time; direction as the rig sees it (its own frames Tx).
"""

from __future__ import annotations

import contextlib
import datetime
import struct
import zlib
from pathlib import Path

import numpy as np

_FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_FILE_HEADER_SIZE = 144
_APPLICATION_ID = 5  # python-can's default; readers do not interpret it
_OBJ_BASE = struct.Struct("<4sHHLL")  # signature, header size, header version, object size, type
_CONTAINER = struct.Struct("<H6xL4x")  # compression method, uncompressed size
_CAN_MESSAGE, _LOG_CONTAINER, _CAN_ERROR_EXT = 1, 10, 73
_ZLIB_DEFLATE = 2
_TIME_ONE_NANS = 2
_DIR_TX, _REMOTE = 0x01, 0x80  # CAN_MESSAGE flags: transmitted, remote frame
_EXT, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000  # flags in the rig's frame ids (SocketCAN's)
_CONTAINER_BYTES = 128 * 1024  # uncompressed objects per container, as python-can writes
_CHUNK_FRAMES = 4096  # frames packed and written together

# One CAN_MESSAGE object: base header, header v1 (flags, client, version, time ns),
# then channel, flags, dlc, identifier, 8 data bytes: 48 bytes, no padding.
_MSG_DTYPE = np.dtype([("sig", "S4"), ("hsize", "<u2"), ("hver", "<u2"), ("osize", "<u4"), ("otype", "<u4"),
                       ("tflags", "<u4"), ("client", "<u2"), ("over", "<u2"), ("ns", "<u8"),
                       ("channel", "<u2"), ("flags", "u1"), ("dlc", "u1"), ("ident", "<u4"), ("data", "V8")])
# A CAN_ERROR_EXT object (rare: one struct per frame is fine): channel, length, flags,
# ecc, position, dlc, frame length, identifier, extended flags, data; 32 bytes.
_ERROR_EXT = struct.Struct("<HHLBBBxLLH2x8s")
_HEADER_BYTES = _OBJ_BASE.size + 16


def _systemtime(timestamp: float) -> tuple[int, ...]:
    t = datetime.datetime.fromtimestamp(round(timestamp, 3), tz=datetime.UTC)
    return (t.year, t.month, t.isoweekday() % 7, t.day, t.hour, t.minute, t.second, t.microsecond // 1000)


class FrameLogError(OSError):
    """Writing a log file failed (a full disk, a removed directory)."""


class FrameLog:
    """Both logs of one run in `out_dir`; `t0` in s since the epoch (ms resolution)."""

    def __init__(self, out_dir: Path, channel: str, t0: float) -> None:
        self.paths = [out_dir / "frames.blf", out_dir / "frames.log"]
        self.channel, self.t0 = channel, t0
        self._pending: list[tuple[int, bool, list]] = []  # (time ns, rx, frames) per batch
        self._pending_frames = 0
        self.frames = 0
        self._raw = bytearray()  # uncompressed objects not yet in a container
        self._uncompressed = _FILE_HEADER_SIZE
        self._last_ns = 0
        self._error: OSError | None = None  # a failed write: the run goes on, close() reports it
        self.blf = self.paths[0].open("wb")
        try:
            self.text = self.paths[1].open("w", encoding="ascii")
            self._header(0)
        except BaseException:
            self.blf.close()
            raise

    def add(self, t_ns: int, frames: list, rx: bool) -> None:
        """A batch of frames at simulated time `t_ns` (ns): (identifier, payload) or
        (identifier, payload, is_error) tuples; identifiers with the EFF flag are
        extended, error frames carry their error class."""
        if frames and self._error is None:
            self._pending.append((t_ns, rx, frames))
            self._pending_frames += len(frames)
            if self._pending_frames >= _CHUNK_FRAMES:
                try:
                    self._write_pending()
                except OSError as exc:  # a full disk: the logs stop, the run goes on
                    self._error = exc

    def close(self) -> None:
        """Write what is left and the final header; FrameLogError if that fails."""
        try:
            if self._error is None:
                self._write_pending()
                self._container(final=True)
                self._header(self.blf.tell())
        except OSError as exc:
            self._error = exc
        finally:
            for f in (self.blf, self.text):
                with contextlib.suppress(OSError):
                    f.close()
        if self._error is not None:
            raise FrameLogError(f"writing the frame logs in {self.paths[0].parent} failed: {self._error}")

    def _write_pending(self) -> None:
        batches, self._pending, self._pending_frames = self._pending, [], 0
        if not batches:
            return
        rows = [(ns, rx, f[0], f[1], len(f) > 2 and f[2]) for ns, rx, frames in batches for f in frames]
        if any(r[4] for r in rows):
            for r in rows:  # an error frame among them: in order, frame by frame
                self._objects([r])
        else:
            self._objects(rows)
        self._text(rows)
        self.frames += len(rows)
        self._last_ns = batches[-1][0]

    def _objects(self, rows: list[tuple]) -> None:
        if len(rows) == 1 and rows[0][4]:
            ns, _, fid, data, _ = rows[0]
            body = _ERROR_EXT.pack(1, 0, 0, 0, 0, min(len(data), 8), 0, fid & 0x1FFFFFFF, 0, data[:8].ljust(8, b"\0"))
            size = _HEADER_BYTES + len(body)
            self._raw += _OBJ_BASE.pack(b"LOBJ", _HEADER_BYTES, 1, size, _CAN_ERROR_EXT)
            self._raw += struct.pack("<LHHQ", _TIME_ONE_NANS, 0, 0, ns) + body
        else:
            a = np.zeros(len(rows), dtype=_MSG_DTYPE)
            a["sig"], a["hsize"], a["hver"], a["osize"], a["otype"] = b"LOBJ", _HEADER_BYTES, 1, 48, _CAN_MESSAGE
            a["tflags"], a["channel"] = _TIME_ONE_NANS, 1
            ns, rx, fid, data, _ = zip(*rows, strict=True)
            a["ns"] = ns
            ids = np.array(fid, dtype=np.uint32)
            a["flags"] = np.where(np.array(rx, dtype=bool), 0, _DIR_TX) | np.where(ids & _RTR, _REMOTE, 0)
            a["dlc"] = [min(len(d), 8) for d in data]  # classic CAN: 8 bytes at most
            a["ident"] = ids & (_EXT | 0x1FFFFFFF)  # BLF's extended flag is the same bit 31
            a["data"] = np.frombuffer(b"".join(d[:8].ljust(8, b"\0") for d in data), dtype="V8")
            self._raw += a.tobytes()
        if len(self._raw) >= _CONTAINER_BYTES:
            self._container(final=False)

    def _container(self, final: bool) -> None:
        while len(self._raw) >= (1 if final else _CONTAINER_BYTES):
            chunk = bytes(self._raw[:_CONTAINER_BYTES])
            del self._raw[:_CONTAINER_BYTES]
            packed = zlib.compress(chunk, 1)
            size = _OBJ_BASE.size + _CONTAINER.size + len(packed)
            self.blf.write(_OBJ_BASE.pack(b"LOBJ", _OBJ_BASE.size, 1, size, _LOG_CONTAINER))
            self.blf.write(_CONTAINER.pack(_ZLIB_DEFLATE, len(chunk)))
            self.blf.write(packed + b"\0" * (size % 4))
            self._uncompressed += _OBJ_BASE.size + _CONTAINER.size + len(chunk)

    def _header(self, file_size: int) -> None:
        count = self.frames if file_size else 0
        stop = self.t0 + self._last_ns / 1e9
        self.blf.seek(0)
        self.blf.write(_FILE_HEADER.pack(b"LOGG", _FILE_HEADER_SIZE, _APPLICATION_ID, 0, 0, 0, 2, 6, 8, 1,
                                         file_size, self._uncompressed, count, 0,
                                         *_systemtime(self.t0), *_systemtime(stop)))
        self.blf.write(b"\0" * (_FILE_HEADER_SIZE - _FILE_HEADER.size))
        self.blf.seek(0, 2)

    def _text(self, rows: list[tuple]) -> None:
        channel, t0 = self.channel, self.t0
        lines = []
        stamp_ns, stamp = -1, ""
        for ns, rx, fid, data, error in rows:
            if ns != stamp_ns:  # a batch shares its time
                stamp_ns, stamp = ns, f"({t0 + ns / 1e9:.6f}) {channel} "
            if error:
                lines.append(f"{stamp}{_ERR | (fid & 0x1FFFFFFF):08X}#{data[:8].hex().upper()}\n")
            else:
                ident = f"{fid & 0x1FFFFFFF:08X}" if fid & _EXT else f"{fid & 0x7FF:03X}"
                payload = f"R{min(len(data), 8) or ''}" if fid & _RTR else data[:8].hex().upper()  # can-utils: 123#R4
                lines.append(f"{stamp}{ident}#{payload} {'R' if rx else 'T'}\n")
        self.text.write("".join(lines))


__all__ = ["FrameLog", "FrameLogError"]
