"""The rig's CAN ports: the python-can wrapper over the virtual bus, and the raw SocketCAN
port's system-call structures (the socket itself needs a kernel with CAN: `make hil`)."""

from __future__ import annotations

import ctypes
import errno
import platform

import can
import pytest

from pyhil.can import ports
from pyhil.can.transport import CanRigError, CanTransport


def test_python_can_port_sends_and_receives_batches():
    a = ports.PythonCanPort(can.Bus(interface="virtual", channel="ports-t1"))
    b = ports.PythonCanPort(can.Bus(interface="virtual", channel="ports-t1"))
    try:
        a.send_many([(0x110, b"\x01\x02"), (0x120, b"\x03"), (0x7FF, bytes(8))])
        got = b.recv_all(1.0)
        assert got == [(0x110, b"\x01\x02", False), (0x120, b"\x03", False), (0x7FF, bytes(8), False)]
        assert b.recv_all(0.0) == [], "nothing waits: at once, empty"
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.skipif(platform.machine() not in ("x86_64", "aarch64"), reason="LP64 layout")
def test_the_mmsg_structures_have_the_kernels_layout():
    """struct msghdr is 56 bytes on LP64 Linux, struct mmsghdr 64, struct can_frame 16."""
    assert ctypes.sizeof(ports._Msghdr) == 56 and ctypes.sizeof(ports._Mmsghdr) == 64
    assert ports._CAN_FRAME.size == 16
    slots = ports._Slots()
    assert slots.iov[3].base - slots.iov[2].base == 16 and slots.msgs[5].hdr.iovlen == 1


def test_unpacking_keeps_the_flags_and_cuts_the_payload_to_its_dlc():
    raw = ports._CAN_FRAME.pack(0x20000004, 8, bytes(range(8))) + ports._CAN_FRAME.pack(0x123, 3, b"abcdefgh")
    assert ports._unpack(raw, 0) == (0x20000004, bytes(range(8)), True)
    assert ports._unpack(raw, 16) == (0x123, b"abc", False)


def test_a_socketcan_bus_that_cannot_be_opened_is_a_clear_error(tmp_path):
    """On this kernel (no CAN) or with no such interface: the message says what to do,
    and nothing is written."""
    try:
        ports.RawSocketCan("vcan-none-9").shutdown()
        pytest.skip("this kernel has CAN and an interface of that name")
    except OSError as exc:
        no_can = exc.errno == errno.EAFNOSUPPORT
    # no SocketCAN in the kernel: `ip link add` cannot help; else: how to make it
    hint = r"this kernel has no SocketCAN.*make hil" if no_can else r"ip link add vcan-none-9 type vcan"
    with pytest.raises(CanRigError, match=r"cannot open socketcan:vcan-none-9: .*" + hint):
        CanTransport("socketcan:vcan-none-9", tmp_path / "out", attach=True)
    assert not (tmp_path / "out").exists()
