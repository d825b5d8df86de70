"""The fuzz harness's input format stays in step with the rig and the DBC.

`make fuzz` runs the harnesses (and their self-test); these cheap checks catch drift
between the three places that know the frame selectors (fuzz_vcu.c, the seed
generator, the rig) and keep the committed seeds and reproducers readable.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from pyhil.can.dbc import load_dbc
from pyhil.rig.nodes import RIG_MESSAGES

ROOT = Path(__file__).resolve().parent.parent
FUZZ = ROOT / "firmware" / "fuzz"
sys.path.insert(0, str(FUZZ))
import gen_seeds  # noqa: E402

DB = load_dbc()


def harness_selectors() -> list[str]:
    """rx_msg[] of fuzz_vcu.c as DBC message names."""
    text = (FUZZ / "fuzz_vcu.c").read_text()
    body = re.search(r"rx_msg\[FZ_RX_COUNT\]\s*=\s*\{(.*?)\};", text, re.S).group(1)
    by_upper = {m.name.upper(): m.name for m in DB.messages}
    return [by_upper[e] for e in re.findall(r"PHSB_MSG_(\w+)", body)]


def test_selectors_agree_between_harness_generator_and_rig():
    assert harness_selectors() == list(gen_seeds.SELECTORS) == list(RIG_MESSAGES)


def parse_seed(data: bytes) -> tuple[int, int]:
    """A recorded seed: sealed frames of the received messages with their DBC length,
    a TASK after each slot, a HOLD at the end. Returns (frames, tasks)."""
    msgs = [DB.get_message_by_name(n) for n in gen_seeds.SELECTORS]
    i = frames = tasks = 0
    while i < len(data) - 1:
        op = data[i]
        i += 1
        if op == gen_seeds.OP_TASK:
            tasks += 1
            continue
        assert op & 0xF0 == gen_seeds.OP_FRAME_SEALED, f"unexpected op 0x{op:02x} at {i - 1}"
        m = msgs[op & 0x0F]
        payload = data[i:i + m.length]
        i += m.length
        m.decode(payload, decode_choices=False)  # a frame the DBC can read
        frames += 1
    assert data[-1] == gen_seeds.OP_HOLD_17
    return frames, tasks


RECORDED = sorted((FUZZ / "seeds" / "frames").glob("ccbc_*"))


@pytest.mark.parametrize("path", RECORDED, ids=lambda p: p.name)
def test_frame_seeds_are_recorded_windows(path):
    frames, tasks = parse_seed(path.read_bytes())
    assert tasks == gen_seeds.WINDOW
    assert frames >= 5 * tasks  # the 10 ms messages at least, every slot


def test_calibration_seeds_start_with_the_default_calibration(lib):
    size = lib.vcu_sizeof_calib()
    for path in (FUZZ / "seeds" / "calib").glob("ccbc_*"):
        data = path.read_bytes()
        assert data[0] % 2 == 0 and data[1:1 + size] == bytes(size)  # XOR mode, nothing changed
        parse_seed(data[1 + size:])


def test_recorded_seeds_and_regressions_are_there():
    assert len(RECORDED) >= 5
    regress = {p.name for p in (FUZZ / "seeds" / "frames").glob("regress_*")}
    documented = set(re.findall(r"`seeds/\*/(regress_\w+)`", (FUZZ / "README.md").read_text()))
    assert regress == documented  # every regression input says what it was
    assert regress <= {p.name for p in (FUZZ / "seeds" / "calib").iterdir()}


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"FUZZ_TARGETS": "frame"}, "no harness 'frame' (there are: frames calib safety)"),
        ({"FUZZ_SECONDS": "abc"}, "FUZZ_SECONDS=abc: a whole number is expected"),
        ({"FUZZ_RUNS": "1e6"}, "FUZZ_RUNS=1e6: a whole number is expected"),
    ],
)
def test_make_fuzz_refuses_a_mistyped_setting_before_building(tmp_path, env, message):
    """A typo in a harness name or a count stops `make fuzz` at once with what is wrong
    (it used to build for minutes, then fail in libFuzzer or run nothing)."""
    import os
    import subprocess

    r = subprocess.run(["bash", str(FUZZ / "run.sh")], capture_output=True, text=True,
                       env={**os.environ, "FUZZ_OUT": str(tmp_path / "out"), **env})
    assert r.returncode == 2 and message in r.stderr
    assert not (tmp_path / "out").exists()
