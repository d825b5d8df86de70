"""trace.mf4 (`pyhil run --trace-format mf4`): the same channels and values as trace.csv,
with units and the modes as value-to-text conversions, read back with asammdf."""

from __future__ import annotations

import builtins
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyhil.controller.types import EnergyMode, WorkMode
from pyhil.rig.mdf import UNITS, MdfError, write_mdf
from pyhil.rig.trace import TRACE_FIELDS, read_trace

asammdf = pytest.importorskip("asammdf")  # installed by make setup (the mdf extra)
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("mf4")
    # 60 s of CCBC from 30 % SoC: EV -> CS within the run, so both modes are in the file
    (d / "s.toml").write_text('[cycle]\nname = "ccbc"\nduration_s = 60\n[battery]\nsoc_initial_pct = 40.5\n'
                              '[run]\ntrace_hz = 10\n')
    r = subprocess.run([sys.executable, "-m", "pyhil", "run", str(d / "s.toml"), "--bus", "ideal", "--out",
                        str(d / "out"), "--trace-format", "mf4", "--no-report", "--quiet"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "trace.mf4" in r.stdout
    return d / "out"


def test_mf4_holds_the_csv_channels_with_units_and_values(run_dir):
    csv = read_trace(run_dir / "trace.csv")
    with asammdf.MDF(run_dir / "trace.mf4") as mdf:
        assert mdf.version == "4.10"
        names = {n for n in mdf.channels_db if n != "t_s" and not n.startswith("time")}
        assert names == set(TRACE_FIELDS[1:])
        for name in ("v_kmh", "soc_pct", "tm_trq_Nm", "fuel_L_cum", "batt_power_kW"):
            sig = mdf.get(name)
            assert sig.unit == UNITS[name]
            np.testing.assert_array_equal(sig.timestamps, csv["t_s"])
            np.testing.assert_array_equal(sig.samples, csv[name])
        bsfc = mdf.get("eng_bsfc_g_per_kWh").samples
        assert np.array_equal(np.isnan(bsfc), np.isnan(csv["eng_bsfc_g_per_kWh"]))


@pytest.mark.parametrize(("name", "enum"), [("energy_mode", EnergyMode), ("work_mode", WorkMode)])
def test_modes_are_integers_shown_as_their_names(run_dir, name, enum):
    csv = read_trace(run_dir / "trace.csv")
    with asammdf.MDF(run_dir / "trace.mf4") as mdf:
        raw = mdf.get(name, raw=True).samples
        text = mdf.get(name).samples  # the conversion applied: the names
    assert [enum(int(v)).name for v in raw] == list(csv[name])
    assert [t.decode() for t in text] == list(csv[name])
    assert len(set(csv[name])) >= 2 or name == "work_mode", "the run crosses an energy-mode switch"


def test_without_asammdf_the_message_says_what_to_install(run_dir, monkeypatch, tmp_path):
    real = builtins.__import__

    def no_asammdf(name, *a, **kw):
        if name.startswith("asammdf"):
            raise ImportError(name)
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_asammdf)
    with pytest.raises(MdfError, match=r"pip install 'pyhil\[mdf\]'"):
        write_mdf(run_dir / "trace.csv", tmp_path / "x.mf4")
    assert not (tmp_path / "x.mf4").exists()


def test_the_start_time_is_the_runs_not_the_conversions(run_dir, tmp_path):
    """asammdf stamps a new file with the time it is made; the run's start goes in."""
    import datetime

    start = datetime.datetime(2026, 1, 2, 3, 4, 5, tzinfo=datetime.UTC)
    write_mdf(run_dir / "trace.csv", tmp_path / "t.mf4", "x", start)
    with asammdf.MDF(tmp_path / "t.mf4") as mdf:
        assert mdf.header.start_time == start
