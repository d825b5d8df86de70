"""Vehicle and component parameters: the paper's Table 1 plus the documented choices.

Everything the paper gives is taken as given; everything it leaves open is a named
parameter here with its default and the reason, so the plant, the table generator and
the docs read one source (docs/parameters.md lists them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

G_MPS2 = 9.81


@dataclass(frozen=True)
class Vehicle:
    """Longitudinal-dynamics parameters (paper Table 1, eq. 15-19)."""

    mass_kg: float = 13100.0  # full load: the paper simulates full load
    frontal_area_m2: float = 7.5
    drag_coeff: float = 0.65
    wheel_radius_m: float = 0.464
    final_drive_ratio: float = 5.33
    # Not in the paper: typical city-bus values, kept as parameters.
    rolling_coeff: float = 0.009
    rotating_mass_factor: float = 1.08
    driveline_eff: float = 0.93
    aux_load_kW: float = 3.0  # 24 V DC/DC, air compressor, HVAC blower

    def shaft_rpm_from_kmh(self, v_kmh: float) -> float:
        """Drive-motor (= clutched engine) shaft speed for a vehicle speed."""
        wheel_rad_s = v_kmh / 3.6 / self.wheel_radius_m
        return wheel_rad_s * self.final_drive_ratio * 60.0 / (2.0 * 3.141592653589793)

    def kmh_from_shaft_rpm(self, n_rpm: float) -> float:
        return n_rpm / self.shaft_rpm_from_kmh(1.0)


@dataclass(frozen=True)
class Scaling:
    """How the public maps become the paper's components (docs/data.md).

    Engine: the ADVISOR 205 kW DDC Series 50 map, torque axis scaled to 147 kW, speed
    kept. Motors: both axes scaled; speed by `*_speed_scale` so that the motor covers the
    bus's speed range, torque so that peak power is the paper's peak power.
    """

    engine_power_kW: float = 147.0
    engine_source_power_kW: float = 205.07
    tm_peak_kW: float = 148.0
    tm_rated_kW: float = 60.0
    tm_source_peak_kW: float = 101.51
    tm_source_cont_kW: float = 54.86
    tm_speed_scale: float = 0.6
    isg_peak_kW: float = 60.0
    isg_rated_kW: float = 45.0
    isg_source_peak_kW: float = 58.12
    isg_speed_scale: float = 0.6

    @property
    def engine_torque_scale(self) -> float:
        return self.engine_power_kW / self.engine_source_power_kW

    @property
    def tm_torque_scale(self) -> float:
        return self.tm_peak_kW / self.tm_source_peak_kW / self.tm_speed_scale

    @property
    def isg_torque_scale(self) -> float:
        return self.isg_peak_kW / self.isg_source_peak_kW / self.isg_speed_scale


@dataclass(frozen=True)
class Pack:
    """LFP pack built from the A123 26650 cell data (scaled by capacity)."""

    capacity_Ah: float = 72.0
    cells_series: int = 100  # about 330 V nominal
    eta_charge: float = 0.9  # paper eq. 13
    eta_discharge: float = 1.0


@dataclass(frozen=True)
class Fuel:
    density_kg_per_L: float = 0.835
    lhv_MJ_per_kg: float = 42.6


@dataclass(frozen=True)
class EngineArea:
    """How Te_min(n) and Te_max(n) are derived from the BSFC map (paper Fig. 7)."""

    bsfc_contour_g_per_kWh: float = 230.0
    # The DDC map's BSFC is flat near its minimum; the optimal curve is the lowest
    # torque whose BSFC is within this band of the speed's minimum.
    optimum_band_g_per_kWh: float = 1.0


@dataclass(frozen=True)
class RigNodes:
    """How the rig's actuator nodes treat the controller's commands (pyhil/rig/actuators.py)."""

    # Real inverters and engine controllers zero their torque when commands stop. 50 ms
    # is five 10 ms command cycles: longer than any single lost or late frame, short
    # enough that a dead controller's last torque does not drive the bus on.
    command_timeout_ms: float = 50.0


@dataclass(frozen=True)
class Params:
    vehicle: Vehicle = field(default_factory=Vehicle)
    scaling: Scaling = field(default_factory=Scaling)
    pack: Pack = field(default_factory=Pack)
    fuel: Fuel = field(default_factory=Fuel)
    engine_area: EngineArea = field(default_factory=EngineArea)
    rig: RigNodes = field(default_factory=RigNodes)
