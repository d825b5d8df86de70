"""The package's files are found the documented way (pyhil.resources): the DBC and the
data through importlib.resources, the built library through PYHIL_LIBVCU or the
checkout's build directory; no module locates files from its own source path."""

from __future__ import annotations

import fnmatch
import re
import tomllib
from importlib.resources import files
from pathlib import Path

import pytest

import pyhil
from pyhil import resources
from pyhil.can.dbc import DEFAULT_DBC, load_dbc
from pyhil.controller import BindingError, load_library
from pyhil.plant.maps import DATA_DIR
from pyhil.rig.cycles import load_cycle

ROOT = Path(__file__).resolve().parent.parent
PKG = Path(pyhil.__file__).parent


def test_the_dbc_is_package_data():
    assert files("pyhil.can") / "phsb.dbc" == DEFAULT_DBC
    assert DEFAULT_DBC.is_relative_to(PKG), "inside the package, installed or not"
    assert len(load_dbc().messages) == 14


def test_there_is_one_dbc_in_the_repository():
    tracked = [p for p in ROOT.rglob("*.dbc") if ".venv" not in p.parts and "build" not in p.parts]
    assert tracked == [PKG / "can" / "phsb.dbc"]


def test_the_data_files_are_package_data():
    assert files("pyhil.plant") / "data" == DATA_DIR
    names = {p.name for p in DATA_DIR.iterdir()}
    assert "SOURCES.md" in names and "engine_advisor_FC_CI205_ddc_s50_bsfc_map.csv" in names
    assert load_cycle("ccbc").duration_s == 1313


def test_pyproject_ships_every_resource_and_package():
    """What `pip install .` (not editable) puts in the wheel: every package, the DBC and
    the data files (a wheel build needs the network for its build backend; this reads
    the same configuration; docs/architecture.md names the manual check)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    include = cfg["packages"]["find"]["include"]
    for init in PKG.rglob("__init__.py"):
        name = ".".join(init.parent.relative_to(PKG.parent).parts)
        assert any(fnmatch.fnmatch(name, pat) for pat in include), name
    data = cfg["package-data"]
    shipped = {p for pkg, pats in data.items() for pat in pats
               for p in (PKG.parent / pkg.replace(".", "/")).glob(pat)}
    wanted = {DEFAULT_DBC, *DATA_DIR.iterdir()}
    assert wanted <= shipped, sorted(map(str, wanted - shipped))


def test_no_module_finds_files_from_its_own_path():
    """Seven modules found the checkout as Path(__file__).parent.parent; the package must
    work installed, where that is site-packages."""
    offenders = [str(p.relative_to(PKG)) for p in PKG.rglob("*.py") if re.search(r"__file__", p.read_text())]
    assert offenders == []


def test_library_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(resources.LIB_ENV, str(tmp_path / "libvcu.so"))
    assert resources.library_path() == tmp_path / "libvcu.so"
    with pytest.raises(BindingError, match=r"libvcu\.so \(from \$PYHIL_LIBVCU\): controller library not built"):
        load_library()


def test_library_found_in_the_checkout_from_a_subdirectory(monkeypatch, lib):
    monkeypatch.delenv(resources.LIB_ENV, raising=False)
    monkeypatch.delenv(resources.BUILD_ENV, raising=False)
    monkeypatch.delenv(resources.ROOT_ENV, raising=False)
    monkeypatch.chdir(ROOT / "firmware" / "vcu_c")
    assert resources.checkout() == ROOT
    assert resources.library_path() == ROOT / "build" / "host" / "libvcu.so"
    assert resources.program("vcu") == ROOT / "build" / "host" / "vcu"


def test_outside_a_checkout_the_message_says_what_to_set(monkeypatch, tmp_path):
    for var in (resources.LIB_ENV, resources.BUILD_ENV, resources.ROOT_ENV):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(resources.ResourceError, match="set PYHIL_LIBVCU"):
        load_library()
    with pytest.raises(resources.ResourceError, match="PYHIL_ROOT"):
        resources.checkout()
    with pytest.raises(resources.ResourceError, match="PYHIL_BUILD_DIR"):
        resources.program("vcu")
    # The package's own data needs no checkout.
    assert load_dbc().messages and load_cycle("manhattan").duration_s > 0


def test_build_dir_and_root_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(resources.LIB_ENV, raising=False)
    monkeypatch.setenv(resources.BUILD_ENV, str(tmp_path / "b"))
    assert resources.library_path() == tmp_path / "b" / "libvcu.so"
    monkeypatch.setenv(resources.ROOT_ENV, str(tmp_path))
    with pytest.raises(resources.ResourceError, match="not a pyhil checkout"):
        resources.checkout()
