"""Shared fixtures: the built controller library, the controller's tables (optimal area, APU
line), helpers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from pyhil.controller import Inputs, Vcu, load_library
from pyhil.plant import maps
from pyhil.plant.params import Params

ROOT = Path(__file__).resolve().parent.parent

settings.register_profile("ci", max_examples=300, stateful_step_count=60, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=5000, stateful_step_count=200, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=50, deadline=None)


@pytest.fixture(scope="session")
def lib():
    return load_library()


@pytest.fixture
def vcu(lib):
    return Vcu(lib)


GEN_TABLES = ROOT / "firmware" / "vcu_c" / "core" / "gen" / "vcu_maps_gen.c"
_TABLE = re.compile(r"static const int16_t (\w+)_([xy])\[\d+\] = \{([^}]*)\};")


def firmware_tables(path: Path = GEN_TABLES) -> dict[str, tuple[list[int], list[int]]]:
    """The lookup tables compiled into the controller, read from the generated C file:
    name -> (x, y) as integers (rpm, dNm, 100 W)."""
    found: dict[str, dict[str, list[int]]] = {}
    for name, axis, values in _TABLE.findall(path.read_text()):
        found.setdefault(name, {})[axis] = [int(v) for v in values.split(",")]
    return {name: (xy["x"], xy["y"]) for name, xy in found.items()}


class Area:
    """The controller's own engine optimal area and APU line, as its tables hold them
    (the rule tests check that it follows them; tests/test_design.py checks the tables
    against the data, independently of the code that generates them), and the
    component curves from the data."""

    def __init__(self) -> None:
        p = Params()
        self.params = p
        self.tables = firmware_tables()
        self.tm = maps.load_motor("tm", p)
        self.isg = maps.load_motor("isg", p)

    def _lookup(self, name: str, x: float, scale: float = 0.1) -> float:
        xs, ys = self.tables[name]
        return float(np.interp(x, xs, ys)) * scale

    def te_min(self, n: float) -> float:
        return self._lookup("eng_te_min", n)

    def te_max(self, n: float) -> float:
        return self._lookup("eng_te_max", n)

    def full_load(self, n: float) -> float:
        return self._lookup("eng_full", n)

    def apu_torque(self, p_kw: float) -> float:
        """The series mode's engine torque for an APU electric power."""
        return self._lookup("apu_trq", p_kw * 10)

    def apu_speed(self, p_kw: float) -> float:
        return self._lookup("apu_spd", p_kw * 10, 1.0)

    def rpm(self, v_kmh: float) -> float:
        return self.params.vehicle.shaft_rpm_from_kmh(v_kmh)


@pytest.fixture(scope="session")
def area() -> Area:
    return Area()


def settle(vcu: Vcu, inputs: Inputs, steps: int = 60):
    """Hold the inputs long enough for the demand filter to settle; last outputs.
    The driver first lifts the accelerator for one step, as the safety layer asks of
    every start (and every recovery) before it allows drive torque."""
    from dataclasses import replace

    out = vcu.step(replace(inputs, acc_pedal_pct=0.0))
    for _ in range(steps):
        out = vcu.step(inputs)
    return out
