"""Where pyhil finds its files, installed (`pip install .`) or in a checkout.

Package data, inside the installed package and read through importlib.resources:

- the CAN database, pyhil/can/phsb.dbc: the one source of the frames, read by the rig
  and by the firmware's codec generator (`make gen`);
- the component maps and drive cycles, pyhil/plant/data/*.csv (sources: SOURCES.md).

Built by `make build`, so not in the package; looked up in this order:

- the controller library: $PYHIL_LIBVCU, else libvcu.so in the build directory;
- the controller programs (vcu, vcu_replay, vcu_golden): in the build directory;
- the build directory: $PYHIL_BUILD_DIR, else build/host of the checkout;
- the checkout (also what the developer tools `pyhil hil|golden|bench|mutation` work
  on: its scenarios/, firmware/, build/ and results/): $PYHIL_ROOT, else the current
  directory or the nearest of its parents holding firmware/CMakeLists.txt.

An installed pyhil used outside a checkout needs PYHIL_LIBVCU (and PYHIL_BUILD_DIR for
a python-can run that starts the vcu program).
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

from pyhil.errors import UserError

LIB_ENV = "PYHIL_LIBVCU"
BUILD_ENV = "PYHIL_BUILD_DIR"
ROOT_ENV = "PYHIL_ROOT"
CHECKOUT_MARKER = Path("firmware") / "CMakeLists.txt"


class ResourceError(UserError):
    """A file pyhil needs is not where the documented lookup says it must be."""


def _package_file(package: str, name: str) -> Path:
    res = files(package) / name
    if not isinstance(res, Path):  # a zipped install: every resource here is read as a file
        raise ResourceError(f"{package}/{name}: pyhil must be installed as files, not zipped")
    return res


def dbc_path() -> Path:
    """The CAN database shipped in the package (pyhil/can/phsb.dbc)."""
    return _package_file("pyhil.can", "phsb.dbc")


def data_dir() -> Path:
    """The component maps and drive cycles shipped in the package (pyhil/plant/data)."""
    return _package_file("pyhil.plant", "data")


def find_checkout(start: Path | None = None) -> Path | None:
    """$PYHIL_ROOT, else `start` (default: the current directory) or the nearest parent
    holding firmware/CMakeLists.txt; None when there is none."""
    env = os.environ.get(ROOT_ENV)
    if env:
        return Path(env).resolve()
    here = (start or Path.cwd()).resolve()
    for d in (here, *here.parents):
        if (d / CHECKOUT_MARKER).is_file():
            return d
    return None


def checkout() -> Path:
    """The checkout the developer tools work on (see the module's text)."""
    root = find_checkout()
    if root is None:
        raise ResourceError(f"not in a pyhil checkout ({Path.cwd()} and its parents hold no {CHECKOUT_MARKER}): "
                            f"run from the repository, or set {ROOT_ENV}")
    if not (root / CHECKOUT_MARKER).is_file():
        raise ResourceError(f"{ROOT_ENV}={root}: no {CHECKOUT_MARKER} there, not a pyhil checkout")
    return root


def build_dir() -> Path:
    """Where `make build` puts the host programs and libvcu.so."""
    env = os.environ.get(BUILD_ENV)
    if env:
        return Path(env)
    root = find_checkout()
    if root is None:
        raise ResourceError(f"no build directory: set {BUILD_ENV} to the directory `make build` built "
                            f"(build/host of a checkout), or run from the checkout")
    return root / "build" / "host"


def library_path() -> Path:
    """The controller library, libvcu.so: $PYHIL_LIBVCU, else in the build directory."""
    env = os.environ.get(LIB_ENV)
    if env:
        return Path(env)
    try:
        return build_dir() / "libvcu.so"
    except ResourceError:
        raise ResourceError(f"controller library libvcu.so not found: set {LIB_ENV} to it, or run from the "
                            "checkout where `make build` built build/host/libvcu.so") from None


def program(name: str) -> Path:
    """A controller program of the host build (vcu, vcu_replay, vcu_golden)."""
    return build_dir() / name


__all__ = [
    "BUILD_ENV",
    "LIB_ENV",
    "ROOT_ENV",
    "ResourceError",
    "build_dir",
    "checkout",
    "data_dir",
    "dbc_path",
    "find_checkout",
    "library_path",
    "program",
]
