"""pyhil: the hardware-in-the-loop rig and tools of the PHSB energy-management controller.

Packages: controller (the ctypes binding to libvcu.so), can (DBC, frames, buses),
plant (parameters, data, component models), design (optimal area, APU line), rig
(scenarios, runner, faults, safety monitor, traces), report, codegen, tools. The
command line is `pyhil` (pyhil.cli); files are found as pyhil.resources documents.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pyhil")
except PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"
