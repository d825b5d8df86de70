"""Shared fixtures: the built controller library, the engine's optimal area, helpers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from pyhil.controller import Inputs, Vcu, load_library
from pyhil.design import optimal_area
from pyhil.plant import maps
from pyhil.plant.params import Params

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


class Area:
    """The engine optimal area and component curves, computed in Python from the data."""

    def __init__(self) -> None:
        p = Params()
        self.params = p
        self.engine = maps.load_engine(p)
        self.area = optimal_area(self.engine, p)
        self.tm = maps.load_motor("tm", p)
        self.isg = maps.load_motor("isg", p)

    def te_min(self, n: float) -> float:
        return float(np.interp(n, self.area.speed_rpm, self.area.te_min_Nm))

    def te_max(self, n: float) -> float:
        return float(np.interp(n, self.area.speed_rpm, self.area.te_max_Nm))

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
