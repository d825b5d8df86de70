"""The verdicts of the HIL checks on the wall clock (pyhil/tools/hil_verdict.py): a
loaded machine makes a check INCONCLUSIVE, never FAIL, and never PASS either. The checks
themselves run on vcan in `make hil`; these are the rules they judge by."""

import argparse
import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pyhil.tools.hil import CHECKS, _attempts, _checks_arg, summary, write_report
from pyhil.tools.hil_verdict import (
    FAIL,
    INCONCLUSIVE,
    PASS,
    SKIPPED,
    MachineLog,
    controller_windows,
    explained_overruns,
    hogged,
    intersect,
    longest,
    machine_lost_s,
    on_time_windows,
    overall,
    verdict,
    worst,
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


def test_the_report_opens_with_a_table_of_the_checks(tmp_path):
    """hil_report.md starts with one row per check run (verdict, figures, reason), so an
    INCONCLUSIVE check reads as such, not as a record with "pass": false (new-user
    trial: 250 lines of JSON); the records follow."""
    rt = {**verdict([], ["the machine never kept time"]), "period_err_p50_us": 1, "period_err_p99_us": 2,
          "period_err_max_us": 3, "overruns": 4, "overruns_machine_explains": 4, "attempts": 3}
    lock = {**verdict([], []), "lockstep_speed_x": 2.1, "table3_vs_sim": {"max_err_mps": 0.0}}
    text = write_report(tmp_path, {"iface": "vcan0", "scenario": "s.toml", "realtime": rt, "lockstep": lock}).read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert rows[0] == "| check | verdict | figures | reason |"
    assert rows[1].startswith("| lockstep | **PASS** | 2.1x real time") and rows[1].endswith("| - |")
    assert rows[2].startswith("| realtime | **INCONCLUSIVE** | period error p50 1 us")
    assert "4 missed periods (4 of them explained by the machine's own stalls)" in rows[2]
    assert rows[2].endswith("| the machine never kept time |")
    assert text.index("## lockstep: PASS") > text.index(rows[2]), "the records after the table"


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


def _delays(t_end: float, step: float = 0.002) -> list:
    """Run-delay samples of a controller that never waits for a CPU."""
    return [(k * step, 0) for k in range(int(t_end / step) + 1)]


def test_machine_lost_counts_stalls_and_run_delay():
    quiet = MachineLog((), _delays(0.2))
    assert machine_lost_s(quiet, 0.0, 0.2) == 0.0
    # A 50 ms stall (the canary woke that late): its overlap with the interval.
    stalled = MachineLog([(0.05, 0.1)], _delays(0.2))
    assert machine_lost_s(stalled, 0.0, 0.2) == pytest.approx(0.05)
    assert machine_lost_s(stalled, 0.08, 0.2) == pytest.approx(0.02)
    assert machine_lost_s(stalled, 0.1, 0.2) == 0.0
    # Run delay (runnable, waiting for a CPU) between the samples that bracket it.
    waited = MachineLog((), [(t, 30_000_000 if t > 0.05 else 0) for t, _ in _delays(0.2)])
    assert machine_lost_s(waited, 0.0, 0.1) == pytest.approx(0.030)
    assert machine_lost_s(waited, 0.06, 0.1) == 0.0
    assert machine_lost_s(MachineLog(), 0.0, 1.0) == 0.0


def test_controller_windows_split_only_where_the_machine_explains():
    pt = [k * 0.01 for k in range(100)]
    gap = [t for t in pt if not 0.3 < t < 0.36]  # 60 ms silent from 0.30 s
    # A machine that lost nothing: the silence is the controller's, the window not cut.
    windows, silent = controller_windows(gap, 0.0, 1.0, 0.025, MachineLog((), _delays(1.0)))
    assert windows == [(0.0, gap[-1])] and len(silent) == 1
    assert silent[0][:2] == pytest.approx((0.3, 0.36)) and silent[0][2] == 0.0
    # The machine stalled for it: the window ends at the gap, no failure.
    windows, silent = controller_windows(gap, 0.0, 1.0, 0.025, MachineLog([(0.301, 0.359)], _delays(1.0)))
    assert silent == [] and windows == [(0.0, 0.3), (pytest.approx(0.36), gap[-1])]
    # A machine that lost only part of it (10 ms of 60) does not excuse the rest.
    assert len(controller_windows(gap, 0.0, 1.0, 0.025, MachineLog([(0.3, 0.31)], ()))[1]) == 1


@given(st.lists(st.floats(0.0, 1.0), max_size=40).map(sorted))
def test_controller_windows_are_on_time_windows_when_the_machine_explains_all(times):
    """With a machine stalled all along, the controller's windows are the plain on-time
    windows and nothing is blamed on it."""
    windows, silent = controller_windows(times, 0.0, 1.0, 0.025, MachineLog([(-1.0, 2.0)], ()))
    assert silent == [] and windows == on_time_windows(times, 0.0, 1.0, 0.025)


def test_explained_overruns():
    assert explained_overruns(MachineLog((), _delays(0.5)), 0.01, 0.002) == 0
    # Stalls of 25 ms and 8 ms: 2 and 1 periods (the 2 ms tolerance); 0.5 ms, none.
    log = MachineLog([(0.1, 0.125), (0.3, 0.308), (0.4, 0.4005)], ())
    assert explained_overruns(log, 0.01, 0.002) == 3
    # A stall and the run delay right after it are one episode: 6 + 5 ms, one period.
    delays = [(0.2, 0), (0.202, 0), (0.207, 5_000_000), (0.209, 5_000_000)]
    assert explained_overruns(MachineLog([(0.196, 0.202)], delays), 0.01, 0.0) == 1
    assert explained_overruns(MachineLog([(0.196, 0.202)], ()), 0.01, 0.0) == 0


def test_worst():
    assert worst([PASS, SKIPPED]) == PASS
    assert worst([PASS, INCONCLUSIVE, SKIPPED]) == INCONCLUSIVE
    assert worst([INCONCLUSIVE, FAIL]) == FAIL
    assert worst([SKIPPED]) == SKIPPED
    assert overall([PASS, SKIPPED], strict=True)


@given(st.lists(st.floats(0.0, 0.05), min_size=1, max_size=200))
def test_next_burst_never_closer_than_half_a_period(turns):
    """Whatever the loop's turns (gaps of 0-50 ms), bursts go out on the grid or at
    least half a period apart."""
    from pyhil.tools.hil import _next_burst

    now, t_next, sent = 0.0, 0.0, []
    for dt in turns:
        now += dt
        if now >= t_next:
            sent.append(now)
            t_next = _next_burst(t_next, now)
    assert all(b - a >= 0.005 - 1e-9 for a, b in itertools.pairwise(sent))


def test_next_burst_keeps_the_grid_on_time():
    from pyhil.tools.hil import _next_burst

    assert _next_burst(1.0, 1.001) == pytest.approx(1.01)
    assert _next_burst(1.0, 1.007) == pytest.approx(1.017)


def test_attempts_keep_the_earlier_reasons():
    runs = iter([verdict([], ["late 1"]), verdict([], ["late 2"]), verdict([], [])])
    r = _attempts(lambda: next(runs))
    assert r["verdict"] == PASS and r["earlier_inconclusive"] == ["late 1", "late 2"]
    assert _attempts(lambda: verdict([], ["late"]), attempts=0)["attempts"] == 1


def test_a_silence_fails_on_a_quiet_machine_only():
    """A PtCmd gap the witnesses do not explain is the controller's when the machine was
    quiet (rig on time, nothing taken); with the rig 100 ms late it is left unjudged."""
    from pyhil.tools.hil import _judge_timing

    sent = [k * 0.01 for k in range(101)]
    pt = [t for t in sent if not 0.3 < t < 0.36]  # 60 ms silent
    quiet = MachineLog((), _delays(1.0))
    failed, unsure = [], []
    windows = _judge_timing(sent, pt, quiet, 0.0, 1.0, failed, unsure)
    assert len(failed) == 1 and failed[0].startswith("no PtCmd for 60 ms from 0.30 s") and unsure == []
    assert windows == [(0.0, 1.0)]
    late_rig = [t for t in sent if not 0.5 < t < 0.6]
    failed, unsure = [], []
    _judge_timing(late_rig, pt, quiet, 0.0, 1.0, failed, unsure)
    assert failed == [] and len(unsure) == 1 and unsure[0].endswith("not judged")
    # Explained by a stall: neither, and the stretch is cut there.
    failed, unsure = [], []
    windows = _judge_timing(sent, pt, MachineLog([(0.3, 0.36)], ()), 0.0, 1.0, failed, unsure)
    assert failed == unsure == [] and len(windows) == 2


def test_silences_at_the_edges_count():
    """A controller that stops sending before the judged range ends, or never sends,
    is silent there: unexplained on a quiet machine."""
    quiet = MachineLog((), _delays(4.0))
    pt = [k * 0.01 for k in range(250)]  # up to 2.49 s, then nothing until 3.8 s
    windows, silent = controller_windows(pt, 1.0, 3.8, 0.025, quiet)
    assert windows == [(1.0, pytest.approx(2.49))] and len(silent) == 1
    assert silent[0][:2] == pytest.approx((2.49, 3.8))
    windows, silent = controller_windows([], 1.0, 3.8, 0.025, quiet)
    assert windows == [] and silent == [(1.0, 3.8, 0.0)]
    late_start = [1.5 + k * 0.01 for k in range(100)]
    assert controller_windows(late_start, 1.0, 2.49, 0.025, quiet)[1][0][:2] == pytest.approx((1.0, 1.5))


def test_a_busy_machine_splits_at_every_gap():
    pt = [t for t in (k * 0.01 for k in range(100)) if not 0.3 < t < 0.36]
    windows, silent = controller_windows(pt, 0.0, 0.99, 0.025, MachineLog(), split_unexplained=True)
    assert len(windows) == 2 and len(silent) == 1


def test_hogged_needs_the_cpu_and_no_stall():
    cpu = [(0.0, 0), (0.1, 90_000_000), (0.2, 95_000_000)]  # 90 ms of 100, then 5 of 100
    assert hogged(MachineLog(cpu=cpu), 0.05, 0.8) == [(0.0, 0.1)]
    # The host stalled the guest meanwhile (the canary late): charged, not hogged.
    assert hogged(MachineLog(stalls=[(0.02, 0.07)], cpu=cpu), 0.05, 0.8) == []
    assert hogged(MachineLog(cpu=[(0.0, 0), (0.01, 10_000_000)]), 0.05, 0.8) == []  # too short


def test_safe_from_needs_every_command_safe():
    from pyhil.tools.hil import _safe_from

    pt = {"tm_trq_req_dNm": 0, "isg_trq_req_dNm": 0, "eng_trq_req_dNm": 0, "clutch_req": 0}
    seen = [{"t": 1.0 + 0.01 * k, **pt} for k in range(10)] + [{"t": 1.0 + 0.01 * k, "work_mode": 0} for k in range(10)]
    assert _safe_from(seen, 1.0)
    assert not _safe_from(seen, 2.0)  # nothing after: not shown safe
    assert not _safe_from([*seen, {"t": 1.05, **pt, "clutch_req": 1}], 1.0)
    assert not _safe_from([*seen, {"t": 1.05, "work_mode": 2}], 1.0)
    assert _safe_from([*seen, {"t": 0.5, "work_mode": 2}], 1.0)  # before: not judged
