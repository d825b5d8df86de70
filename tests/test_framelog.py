"""The bus logs (pyhil.can.framelog) read back by python-can's own readers: every
frame's time, identifier, flags, direction and payload, across containers and chunks."""

from __future__ import annotations

import random

import can
import pytest

from pyhil.can.framelog import FrameLog, FrameLogError

T0 = 1_765_000_000.123  # a real date, whole milliseconds
EFF, RTR = 0x80000000, 0x40000000


def batches(n_steps: int, seed: int = 3) -> list[tuple[float, list, bool]]:
    """Steps of sent frames (standard, some extended or remote) and received ones (some
    error frames), with random payloads of every length."""
    rng = random.Random(seed)
    out = []
    for k in range(n_steps):
        sent = []
        for _ in range(rng.randrange(0, 5)):
            kind = rng.random()
            fid = rng.randrange(0x800)
            if kind < 0.1:
                fid = EFF | rng.randrange(0x20000000)
            elif kind < 0.15:
                fid |= RTR
            sent.append((fid, bytes(rng.randrange(256) for _ in range(rng.randrange(9)))))
        got = [(rng.randrange(0x800), bytes(rng.randrange(256) for _ in range(8)), False)
               for _ in range(rng.randrange(0, 4))]
        if k % 97 == 5:
            got.append((0x20000004, bytes([0, 4, 0, 0, 0, 0, 0, 0]), True))  # controller problem
        out.append((k * 0.01, sent, False))
        out.append((k * 0.01, got, True))
    return out


def expected(data: list[tuple[float, list, bool]]) -> list[tuple]:
    rows = []
    for t, frames, rx in data:
        for f in frames:
            fid, payload = f[0], f[1]
            error = len(f) > 2 and f[2]
            rows.append((round(T0 + t, 6), fid & 0x1FFFFFFF, bool(fid & EFF), bool(fid & RTR), error,
                         rx, b"" if fid & RTR else payload, len(payload)))
    return rows


def read(msgs) -> list[tuple]:
    return [(round(m.timestamp, 6), m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame,
             m.is_rx, b"" if m.is_remote_frame else bytes(m.data), m.dlc) for m in msgs]


@pytest.mark.parametrize("n_steps", [1, 50, 4000])  # 4000 steps: several chunks and containers
def test_both_logs_read_back_frame_for_frame(tmp_path, n_steps):
    data = batches(n_steps)
    log = FrameLog(tmp_path, "vcan0", T0)
    for t, frames, rx in data:
        log.add(round(t * 1e9), frames, rx)
    log.close()
    want = expected(data)
    with can.BLFReader(str(tmp_path / "frames.blf")) as r:
        blf = read(r)
        assert r.object_count == len(want)
        assert r.start_timestamp == pytest.approx(T0, abs=1e-6)
        assert r.stop_timestamp == pytest.approx(T0 + data[-1][0], abs=1e-3)
    # BLF error frames keep their identifier; their direction is not recorded.
    assert [b[:5] + ((b[5],) if not b[4] else ()) + b[6:] for b in blf] == \
           [w[:5] + ((w[5],) if not w[4] else ()) + w[6:] for w in want]
    assert n_steps < 50 or any(w[3] and w[7] for w in want), "remote frames with a length read back"
    text = read(can.LogReader(str(tmp_path / "frames.log")))
    assert len(text) == len(want)
    for x, w in zip(text, want, strict=True):
        if w[4]:
            # candump's error frame: the error class with CAN_ERR_FLAG as a 29-bit
            # identifier, no direction (python-can's reader calls only bus errors errors).
            assert (x[0], x[1], x[2], x[6], x[7]) == (w[0], w[1], True, w[6], w[7])
        else:
            assert x == w


def test_an_empty_run_is_a_valid_empty_log(tmp_path):
    FrameLog(tmp_path, "vcan0", T0).close()
    with can.BLFReader(str(tmp_path / "frames.blf")) as r:
        assert list(r) == [] and r.object_count == 0
    assert (tmp_path / "frames.log").read_text() == ""


def test_a_failed_write_is_reported(tmp_path):
    log = FrameLog(tmp_path, "vcan0", T0)
    log.add(0, [(0x100, b"\x01")], False)

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, b):
            raise OSError(28, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

    log.text = Full(log.text)
    with pytest.raises(FrameLogError, match="No space left"):
        log.close()


def test_a_write_failing_mid_run_stops_the_logs_and_is_reported_at_close(tmp_path):
    """A full disk while the run goes on: the run is not stopped by it, close() says so."""
    log = FrameLog(tmp_path, "vcan0", T0)

    def full(_data):
        raise OSError(28, "No space left on device")

    log.blf.write = full  # type: ignore[method-assign]
    for k in range(3000):  # past one chunk: a write happens inside add()
        log.add(k * 10_000_000, [(0x100, bytes(8)), (0x101, bytes(8))], False)
    with pytest.raises(FrameLogError, match="No space left"):
        log.close()
    assert log.blf.closed and log.text.closed


def test_a_payload_longer_than_classic_cans_is_cut_to_8_bytes(tmp_path):
    log = FrameLog(tmp_path, "vcan0", T0)
    log.add(0, [(0x100, bytes(range(12)))], False)
    log.close()
    for path in ("frames.blf", "frames.log"):
        (m,) = list(can.LogReader(str(tmp_path / path)))
        assert bytes(m.data) == bytes(range(8)) and m.dlc == 8, path
