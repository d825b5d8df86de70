"""The `pyhil` command line: user errors in one line (exit 2), bugs with their
traceback, argument checks, help on every argument, --version, no progress bar off a
terminal."""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import pyhil
from pyhil import cli
from pyhil.errors import UserError

ROOT = Path(__file__).resolve().parent.parent
SHORT = '[cycle]\nname = "ccbc"\nduration_s = 3\n[battery]\nsoc_initial_pct = 50\n'


def pyhil_cmd(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pyhil", *args], capture_output=True, text=True, cwd=cwd)


def short_scenario(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


def test_a_user_error_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    def refuse(_path):
        raise UserError("scenario.toml: field 'x' is wrong")

    monkeypatch.setattr("pyhil.rig.scenario.load_scenario", refuse)
    assert cli.main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == "pyhil: error: scenario.toml: field 'x' is wrong\n"


@pytest.mark.parametrize("exc", [ValueError("a bug"), OSError("a bug"), KeyError("a bug")])
def test_a_bug_keeps_its_traceback(tmp_path, monkeypatch, exc):
    """The CLI caught every ValueError and OSError as a user error, hiding bugs."""

    def broken(_path):
        raise exc

    monkeypatch.setattr("pyhil.rig.scenario.load_scenario", broken)
    with pytest.raises(type(exc)):
        cli.main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")])


def test_a_library_that_is_not_one_is_a_user_error(tmp_path, monkeypatch):
    """PYHIL_LIBVCU pointing at the static archive ended in ctypes' OSError traceback."""
    from pyhil.controller.binding import BindingError, load_library

    fake = tmp_path / "libvcu_core.a"
    fake.write_bytes(b"!<arch>\n")
    monkeypatch.setenv("PYHIL_LIBVCU", str(fake))
    with pytest.raises(BindingError, match=r"libvcu_core\.a \(from \$PYHIL_LIBVCU\): not a loadable controller"):
        load_library()


def test_an_unhandled_ctrl_c_is_exit_130_without_a_traceback(tmp_path, capsys, monkeypatch):
    """A second Ctrl-C while a parallel run's cluster shuts down came out of Dask as a
    traceback."""

    def interrupted(_path):
        raise KeyboardInterrupt

    monkeypatch.setattr("pyhil.rig.scenario.load_scenario", interrupted)
    assert cli.main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 130
    assert capsys.readouterr().err.strip() == "pyhil: interrupted"


def test_an_unreachable_scheduler_is_a_user_error_soon(monkeypatch):
    """A mistyped scheduler address held a run for Dask's 30 s default."""
    from pyhil import parallel

    monkeypatch.setattr(parallel, "SCHEDULER_TIMEOUT_S", 1)
    with socket.socket() as s:  # a port nobody listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(parallel.ParallelError, match=rf"cannot reach the Dask scheduler tcp://127.0.0.1:{port} "
                                                         r"\(waited 1 s\)"):
            parallel.run_jobs(abs, [1, 2], workers=2, scheduler=f"tcp://127.0.0.1:{port}")


def test_every_user_error_class_derives_from_user_error():
    from pyhil.can.dbc import DbcError
    from pyhil.can.transport import CanRigError, ControllerLostError
    from pyhil.controller import BindingError
    from pyhil.plant.maps import DataFileError
    from pyhil.resources import ResourceError
    from pyhil.rig.faultspec import FaultSpecError
    from pyhil.rig.scenario import ScenarioError
    from pyhil.rig.trace import TraceError
    from pyhil.tools.golden import GoldenError
    from pyhil.tools.mutation import MutationError

    for cls in (DbcError, CanRigError, ControllerLostError, BindingError, DataFileError, ResourceError,
                FaultSpecError, ScenarioError, TraceError, GoldenError, MutationError):
        assert issubclass(cls, UserError), cls
        assert not issubclass(cls, (ValueError, OSError)), f"{cls}: a user error, not a builtin error type"


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"pyhil {pyhil.__version__}"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert pyhil.__version__ == project["version"], "the installed distribution's version"


@pytest.mark.parametrize("hz", ["0", "-5", "1000", "100.5", "fast", "nan"])
def test_trace_rate_outside_its_range_is_refused(tmp_path, capsys, hz):
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", str(short_scenario(tmp_path)), "--out", str(tmp_path / "o"), "--trace-hz", hz])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--trace-hz" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists(), "refused before anything is written"


@pytest.mark.parametrize("argv", [["run", "SC"], ["faults"], ["regress", "SUITE"], ["hil"], ["mutation"]])
@pytest.mark.parametrize("under", [False, True])
def test_an_output_folder_that_is_a_file_is_refused(tmp_path, capsys, argv, under):
    """--out naming an existing file (or a folder inside one) failed deep in a run with
    FileExistsError or NotADirectoryError."""
    (tmp_path / "afile").write_text("keep me")
    out = tmp_path / "afile" / "sub" if under else tmp_path / "afile"
    args = [str(short_scenario(tmp_path)) if a == "SC" else str(tmp_path) if a == "SUITE" else a for a in argv]
    with pytest.raises(SystemExit) as exc:
        cli.main([*args, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "is not a folder" in err and "Traceback" not in err
    assert (tmp_path / "afile").read_text() == "keep me"


@pytest.mark.parametrize("hz", ["0.1", "10", "100"])
def test_trace_rates_of_the_documented_range_are_taken(hz):
    args = cli.build_parser().parse_args(["run", "s.toml", "--out", "o", "--trace-hz", hz])
    assert args.trace_hz == float(hz)


@pytest.mark.parametrize("n", ["0", "1", "-3"])
def test_compare_needs_two_samples_at_least(tmp_path, capsys, n):
    with pytest.raises(SystemExit) as exc:
        cli.main(["compare", str(tmp_path), str(tmp_path), "--samples", n])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--samples" in err and "at least 2" in err and "Traceback" not in err


def test_compare_of_a_file_says_it_is_no_run_folder(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert cli.main(["compare", str(tmp_path / "afile"), str(tmp_path / "afile")]) == 2
    assert "afile: a file, not a run folder" in capsys.readouterr().err


def test_compare_of_a_folder_without_trace_is_a_user_error(tmp_path, capsys):
    assert cli.main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pyhil: error: ") and "trace.csv" in err and err.count("\n") == 1


def _actions(parser: argparse.ArgumentParser, where: str = "pyhil"):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, p in a.choices.items():
                yield from _actions(p, f"{where} {name}")
        elif not isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            yield where, a


def test_every_argument_has_a_help_text():
    missing = [f"{where} {a.option_strings or a.dest}" for where, a in _actions(cli.build_parser())
               if not a.help or a.help == argparse.SUPPRESS]
    assert missing == []


def test_every_subcommand_has_a_help_line():
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    assert set(helps) >= {"run", "compare", "demo", "faults", "busload", "hil", "golden", "bench", "mutation"}
    assert all(helps.values())


def test_no_progress_bar_when_stderr_is_not_a_terminal(tmp_path, lib):
    r = pyhil_cmd("run", str(short_scenario(tmp_path)), "--out", str(tmp_path / "o"), "--no-report")
    assert r.returncode == 0, r.stderr
    assert "sim-s" not in r.stderr and "\r" not in r.stderr, "tqdm's bar goes to stderr only on a terminal"
    assert "km" in r.stdout


def test_tools_are_subcommands():
    for name in ("hil", "golden", "bench", "mutation"):
        r = pyhil_cmd(name, "--help")
        assert r.returncode == 0 and r.stdout.startswith(f"usage: pyhil {name}"), r.stderr


def test_run_fails_when_its_own_verdict_fails(tmp_path):
    """A fault scenario whose expectation fails (a detection within 10 ms that takes
    40 ms) makes `pyhil run` exit 1, as `pyhil faults` does; it exited 0 (new-user
    trial)."""
    text = (ROOT / "scenarios" / "faults" / "crc.toml").read_text()
    assert "detect_within_ms = 40" in text
    p = tmp_path / "crc_strict.toml"
    p.write_text(text.replace("detect_within_ms = 40", "detect_within_ms = 10"))
    r = pyhil_cmd("run", str(p), "--out", str(tmp_path / "o"), "--no-report")
    assert r.returncode == 1, r.stdout + r.stderr
    r = pyhil_cmd("run", str(ROOT / "scenarios" / "faults" / "crc.toml"), "--out", str(tmp_path / "o2"), "--no-report")
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_run_that_empties_the_battery_fails_and_says_so(tmp_path):
    """76 km/h held in CS from 8 % on a 1 Ah pack: the 45 kW APU cannot carry the bus,
    the pack runs below 0 % and the bus falls behind (new-user trial: -3.2 % SoC on a
    40 min highway stretch, exit 0, no word). Both are said; the empty pack fails."""
    rows = ["time_s,speed_kmh", *(f"{t},{min(76.0, t * 76.0 / 60.0):.2f}" for t in range(91))]
    (tmp_path / "hw.csv").write_text("\n".join(rows) + "\n")
    p = tmp_path / "hw.toml"
    p.write_text('[cycle]\npath = "hw.csv"\n[battery]\nsoc_initial_pct = 8\ncapacity_Ah = 1\n[run]\nbus = "ideal"\n')
    r = pyhil_cmd("run", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "warning: the battery ran empty at t = " in r.stderr and "behind its cycle" in r.stderr, r.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["battery_empty_at_s"] > 0 and s["soc_min_pct"] < 0 and s["behind_3kmh_s"] > 1
    assert "## Warnings" in (tmp_path / "o" / "report.md").read_text()


def test_an_out_folder_that_cannot_be_written_is_refused_in_one_line(tmp_path, capsys, monkeypatch):
    """An --out under a read-only file system (or a folder not the user's) is refused
    before the run, in argparse's one line; it was a traceback at the end (OSError:
    Read-only file system)."""
    import os

    from pyhil import argtypes

    real_access = os.access
    monkeypatch.setattr(argtypes.os, "access", lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode))
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", str(short_scenario(tmp_path)), "--out", str(tmp_path / "o" / "deeper")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{tmp_path} is not writable" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_the_socketcan_hint_fits_the_kernel():
    """No SocketCAN in the kernel (EAFNOSUPPORT): `ip link add` cannot help, say so;
    a missing interface: how to make it."""
    import errno

    from pyhil.can.transport import socketcan_hint

    none = socketcan_hint("vcan9", OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol"))
    assert "no SocketCAN" in none and "ip link" not in none and "make hil" in none
    missing = socketcan_hint("vcan9", OSError(errno.ENODEV, "No such device"))
    assert "ip link add vcan9 type vcan" in missing
