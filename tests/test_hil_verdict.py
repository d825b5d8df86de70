"""The verdicts of the HIL checks on the wall clock (pyhil/tools/hil_verdict.py): a
loaded machine makes a check INCONCLUSIVE, never FAIL, and never PASS either. The checks
themselves run on vcan in `make hil`; these are the rules they judge by."""

import argparse
import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pyhil.tools.hil import CHECKS, _attempts, _checks_arg, summary
from pyhil.tools.hil_verdict import (
    FAIL,
    INCONCLUSIVE,
    PASS,
    intersect,
    longest,
    on_time_windows,
    overall,
    verdict,
)


def test_windows_split_at_a_late_burst():
    # 10 ms bursts from 0 to 1 s, then 100 ms late, then on time again to 2 s.
    times = [i * 0.01 for i in range(101)] + [1.1 + i * 0.01 for i in range(91)]
    w = on_time_windows(times, 0.0, 2.0, 0.025)
    assert len(w) == 2
    assert w[0] == pytest.approx((0.0, 1.0))
    assert w[1] == pytest.approx((1.1, 2.0))
    assert longest(w) == pytest.approx(1.0)


def test_windows_only_inside_the_range():
    times = [i * 0.01 for i in range(301)]
    assert on_time_windows(times, 1.0, 2.0, 0.025) == [pytest.approx((1.0, 2.0))]
    assert on_time_windows([], 0.0, 1.0, 0.025) == []
    assert on_time_windows([0.5], 0.0, 1.0, 0.025) == []  # one event is no stretch
    assert longest([]) == 0.0


def test_a_rig_always_late_has_no_window():
    times = [i * 0.03 for i in range(100)]
    assert on_time_windows(times, 0.0, 3.0, 0.025) == []


def test_intersect():
    a = [(0.0, 1.0), (2.0, 3.0)]
    b = [(0.5, 2.5)]
    assert intersect(a, b) == [(0.5, 1.0), (2.0, 2.5)]
    assert intersect(b, a) == [(0.5, 1.0), (2.0, 2.5)]
    assert intersect(a, []) == []
    assert intersect([(0.0, 1.0)], [(1.0, 2.0)]) == []  # touching is no overlap


@given(st.lists(st.floats(0.0, 10.0), max_size=60).map(sorted), st.floats(0.001, 1.0))
def test_windows_hold_only_events_on_time(times, gap):
    """Every window lies in the range, starts and ends at an event, and no two events
    inside it are more than `gap` apart; windows do not overlap."""
    w = on_time_windows(times, 2.0, 8.0, gap)
    inside = [t for t in times if 2.0 <= t <= 8.0]
    for lo, hi in w:
        assert lo in inside and hi in inside and lo <= hi
        pts = [t for t in inside if lo <= t <= hi]
        assert all(b - a <= gap for a, b in itertools.pairwise(pts))
    assert all(a[1] < b[0] for a, b in itertools.pairwise(w))


@given(st.lists(st.tuples(st.floats(0, 10), st.floats(0, 10)).map(sorted), max_size=8),
       st.lists(st.tuples(st.floats(0, 10), st.floats(0, 10)).map(sorted), max_size=8), st.floats(0, 10))
def test_intersect_is_the_common_cover(a, b, x):
    def norm(ws):  # sorted, merged: what on_time_windows gives
        out = []
        for lo, hi in sorted(ws):
            if out and lo <= out[-1][1]:
                out[-1] = (out[-1][0], max(out[-1][1], hi))
            else:
                out.append((lo, hi))
        return out

    a, b = norm(a), norm(b)
    both = intersect(a, b)

    def inside(ws, t):
        return any(lo < t < hi for lo, hi in ws)

    assert inside(both, x) == (inside(a, x) and inside(b, x))


def test_verdicts():
    assert verdict([], []) == {"verdict": PASS, "pass": True, "why": "", "inconclusive": ""}
    v = verdict(["no torque"], ["flood too slow"])
    assert v["verdict"] == FAIL and not v["pass"] and v["why"] == "no torque"
    v = verdict([], ["flood too slow", "rig late"])
    assert v["verdict"] == INCONCLUSIVE and not v["pass"] and v["inconclusive"] == "flood too slow; rig late"


def test_overall():
    assert overall([PASS, PASS], strict=True)
    assert overall([PASS, INCONCLUSIVE], strict=False)
    assert not overall([PASS, INCONCLUSIVE], strict=True)
    assert not overall([FAIL, PASS], strict=False)
    assert overall([], strict=True)


def test_attempts_stop_at_the_first_conclusive_run():
    runs = iter([verdict([], ["late"]), verdict(["broken"], []), verdict([], [])])
    r = _attempts(lambda: next(runs))
    assert r["verdict"] == FAIL and r["attempts"] == 2


def test_attempts_give_up_inconclusive():
    calls = []

    def once():
        calls.append(1)
        return verdict([], ["late"])

    r = _attempts(once, attempts=3)
    assert r["verdict"] == INCONCLUSIVE and r["attempts"] == 3 and len(calls) == 3


def test_checks_arg():
    assert _checks_arg("realtime, port") == ("realtime", "port")
    with pytest.raises(argparse.ArgumentTypeError, match=r"unknown check nosuch.*lockstep"):
        _checks_arg("realtime,nosuch")
    with pytest.raises(argparse.ArgumentTypeError):
        _checks_arg(",")
    assert set(_checks_arg(",".join(CHECKS))) == set(CHECKS)


def test_summary_names_the_reason():
    c = {**verdict([], ["the rig sent late"]), "period_err_p50_us": 1, "period_err_p99_us": 2,
         "period_err_max_us": 3, "overruns": 0, "attempts": 3}
    line = summary("realtime", c)
    assert line.startswith("hil: realtime INCONCLUSIVE: the rig sent late (period error p50 1 us")
    port = {"verdict": FAIL, "flood_and_stop": {**verdict(["no clean stop"], []), "attempts": 1},
            "link": {**verdict([], []), "verdict": PASS}}
    assert summary("port", port).startswith("hil: port FAIL: flood_and_stop: no clean stop (PtCmd per 10 ms None")
    # A check that ended in an exception has no figures: the line still says why.
    assert summary("lockstep", {**verdict(["OSError"], [])}) == "hil: lockstep FAIL: OSError"


def test_burst_frames_equal_the_codec_and_count_on():
    """The cached frames are the codec's, sealed with a counter that runs 0..15 per
    message whatever the values, and a changed value gets its own encoding."""
    import struct

    from pyhil.can.codec import FrameCodec
    from pyhil.can.e2e import frame_checksum
    from pyhil.tools.hil import _Burst

    burst, ref = _Burst(FrameCodec()), FrameCodec()
    for k in range(40):
        sig = {"acc_pedal_pml": 20.0 if k % 3 else 0.0}
        raw = burst.frame("DRV_Pedal", sig)
        fid, dlc, data = struct.unpack("=IB3x8s", raw)
        want_id, want = ref.encode("DRV_Pedal", sig, counter=k % 16)
        assert (fid, data[:dlc]) == (want_id, want)
        assert data[dlc - 2] >> 4 == k % 16 and data[dlc - 1] == frame_checksum(fid, data[:dlc])
