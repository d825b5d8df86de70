"""The rig's handle on a CAN interface: frames as (identifier, payload, kind) tuples,
sent and received in batches.

`RawSocketCan` talks to a SocketCAN interface directly: one `sendmmsg` system call for
a step's frames and one `recvmmsg` for all frames waiting, with the frames packed into
preallocated buffers. Under emulation (the QEMU VM of `make hil`) python-can's per-frame
work (a Message object, select and recvmsg with ancillary data for each frame) cost
about 0.5 ms a frame and capped the lockstep well below real time. `PythonCanPort` wraps
any other python-can bus (virtual, slcan, pcan, ...) behind the same calls.

A frame's kind: "data", or "error" for an error frame (its identifier the error class).
Extended and remote frames are passed with their flags in the identifier (the rig's
messages are all standard data frames, so they simply match nothing).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import select
import socket
import struct
from collections.abc import Iterable, Sequence

import can

Frame = tuple[int, bytes, bool]  # identifier (with EFF/RTR flags), payload, is an error frame

_CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: id, dlc, 3 bytes padding, data
_EFF, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000
_ERR_MASK = 0x1FFFFFFF
_MSG_DONTWAIT = 0x40
_CAN_RAW_ERR_FILTER = 2  # linux/can/raw.h; the socket module does not export it
_SLOTS = 64  # frames per system call
_RCVBUF_BYTES = 4 << 20


class _Iovec(ctypes.Structure):
    _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]


class _Msghdr(ctypes.Structure):
    _fields_ = [("name", ctypes.c_void_p), ("namelen", ctypes.c_uint32), ("iov", ctypes.POINTER(_Iovec)),
                ("iovlen", ctypes.c_size_t), ("control", ctypes.c_void_p), ("controllen", ctypes.c_size_t),
                ("flags", ctypes.c_int)]


class _Mmsghdr(ctypes.Structure):
    _fields_ = [("hdr", _Msghdr), ("len", ctypes.c_uint)]


def _libc_mmsg():
    """libc's sendmmsg and recvmmsg, or None (another C library, another OS)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        send, recv = libc.sendmmsg, libc.recvmmsg
    except (OSError, AttributeError, TypeError):
        return None
    send.argtypes = [ctypes.c_int, ctypes.POINTER(_Mmsghdr), ctypes.c_uint, ctypes.c_int]
    recv.argtypes = [ctypes.c_int, ctypes.POINTER(_Mmsghdr), ctypes.c_uint, ctypes.c_int, ctypes.c_void_p]
    send.restype = recv.restype = ctypes.c_int
    return send, recv


class _Slots:
    """`_SLOTS` can_frame buffers with their iovecs and mmsghdrs, built once."""

    def __init__(self) -> None:
        self.buf = ctypes.create_string_buffer(_CAN_FRAME.size * _SLOTS)
        self.iov = (_Iovec * _SLOTS)()
        self.msgs = (_Mmsghdr * _SLOTS)()
        base = ctypes.addressof(self.buf)
        for i in range(_SLOTS):
            self.iov[i].base, self.iov[i].len = base + i * _CAN_FRAME.size, _CAN_FRAME.size
            self.msgs[i].hdr.iov = ctypes.pointer(self.iov[i])
            self.msgs[i].hdr.iovlen = 1


class RawSocketCan:
    """A CAN_RAW socket on `channel` that also receives error frames; blocking sends,
    receives that wait at most the given time. OSError if the interface is missing.

    `wake_ids`: a second socket that receives only these (standard) identifiers, for
    `wait_wake`: the rig sleeps until the controller's last reply of a step instead of
    waking at its first. Each wake-up costs two context switches, which under
    emulation took a fifth of the lockstep's time when the rig woke frame by frame."""

    def __init__(self, channel: str, wake_ids: Sequence[int] = ()) -> None:
        self.sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        self.wake: socket.socket | None = None
        try:
            self.sock.setsockopt(socket.SOL_CAN_RAW, _CAN_RAW_ERR_FILTER, struct.pack("=I", _ERR_MASK))
            # Room for a busy bus while the rig sleeps on the wake socket (the kernel caps
            # it at net.core.rmem_max; the default holds a few hundred frames).
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF_BYTES)
            self.sock.bind((channel,))
            if wake_ids:
                self.wake = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
                mask = 0x7FF | _EFF | _RTR
                self.wake.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER,
                                     b"".join(struct.pack("=II", i, mask) for i in wake_ids))
                self.wake.bind((channel,))
                self.wake.setblocking(False)
        except OSError:
            self.shutdown()
            raise
        self.fd = self.sock.fileno()
        self._mmsg = _libc_mmsg()
        self._tx, self._rx, self._wake_slots = _Slots(), _Slots(), _Slots()

    @property
    def has_wake(self) -> bool:
        return self.wake is not None

    def wait_wake(self, timeout: float) -> bool:
        """Wait at most `timeout` (s) for a frame of `wake_ids`; True if one came (it is
        discarded: the frames themselves are read from the main socket)."""
        if self.wake is None:
            return True
        ready, _, _ = select.select([self.wake], [], [], timeout)
        if not ready:
            return False
        # All that came (one a step; more from a restarted controller, or a stopped one's
        # safe AuxCmd): one left behind would wake every later wait a step early.
        if self._mmsg is not None:
            while self._mmsg[1](self.wake.fileno(), self._wake_slots.msgs, _SLOTS, _MSG_DONTWAIT, None) == _SLOTS:
                pass
        else:
            with contextlib.suppress(BlockingIOError):
                while True:
                    self.wake.recv(_CAN_FRAME.size)
        return True

    def send_many(self, frames: Sequence[tuple[int, bytes]]) -> None:
        if self._mmsg is None:
            for fid, data in frames:
                self.sock.send(_CAN_FRAME.pack(fid, len(data), data))
            return
        sendmmsg = self._mmsg[0]
        for start in range(0, len(frames), _SLOTS):
            chunk = frames[start:start + _SLOTS]
            for i, (fid, data) in enumerate(chunk):
                _CAN_FRAME.pack_into(self._tx.buf, i * _CAN_FRAME.size, fid, len(data), data)
            done = 0
            while done < len(chunk):  # a full transmit queue sends part: the rest again
                n = sendmmsg(self.fd, ctypes.byref(self._tx.msgs[done]), len(chunk) - done, 0)
                if n < 0:
                    err = ctypes.get_errno()
                    raise OSError(err, f"sendmmsg: {os.strerror(err)}")
                done += n

    def recv_all(self, timeout: float) -> list[Frame]:
        """The frames waiting now, or the first that comes within `timeout` (s) with
        whatever came with it; [] if none."""
        if timeout > 0.0:  # for none, the non-blocking reads below say so themselves
            ready, _, _ = select.select([self.fd], [], [], timeout)
            if not ready:
                return []
        out: list[Frame] = []
        if self._mmsg is None:
            while True:
                try:
                    raw = self.sock.recv(_CAN_FRAME.size, _MSG_DONTWAIT)
                except BlockingIOError:
                    return out
                out.append(_unpack(raw, 0))
        recvmmsg = self._mmsg[1]
        while True:
            n = recvmmsg(self.fd, self._rx.msgs, _SLOTS, _MSG_DONTWAIT, None)
            if n < 0:
                err = ctypes.get_errno()
                if err in (11, 4):  # EAGAIN: nothing more; EINTR: try with the next call
                    return out
                raise OSError(err, f"recvmmsg: {os.strerror(err)}")
            out.extend([(fid, data[:dlc], bool(fid & _ERR))
                        for fid, dlc, data in _CAN_FRAME.iter_unpack(self._rx.buf.raw[:n * _CAN_FRAME.size])])
            if n < _SLOTS:
                return out

    def shutdown(self) -> None:
        self.sock.close()
        if self.wake is not None:
            self.wake.close()


def _unpack(raw: bytes, offset: int) -> Frame:
    fid, dlc, data = _CAN_FRAME.unpack_from(raw, offset)
    return fid, data[:min(dlc, 8)], bool(fid & _ERR)


class PythonCanPort:
    """Any python-can bus behind the batch calls (one frame per python-can call)."""

    has_wake = False

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def wait_wake(self, timeout: float) -> bool:
        return True

    def send_many(self, frames: Iterable[tuple[int, bytes]]) -> None:
        send = self.bus.send
        for fid, data in frames:
            send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def recv_all(self, timeout: float) -> list[Frame]:
        out: list[Frame] = []
        msg = self.bus.recv(timeout=timeout)
        while msg is not None:
            fid = msg.arbitration_id | (_EFF if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0)
            out.append((fid | (_ERR if msg.is_error_frame else 0), bytes(msg.data), bool(msg.is_error_frame)))
            msg = self.bus.recv(timeout=0.0)
        return out

    def shutdown(self) -> None:
        self.bus.shutdown()


__all__ = ["Frame", "PythonCanPort", "RawSocketCan"]
