"""Longitudinal dynamics (paper eq. 15-19) with friction brakes."""

from __future__ import annotations

import math

from pyhil.plant.params import G_MPS2, Vehicle


class Longitudinal:
    def __init__(self, vehicle: Vehicle, mass_kg: float, grade_pct: float = 0.0) -> None:
        self.p = vehicle
        self.mass_kg = mass_kg
        alpha = math.atan(grade_pct / 100.0)
        self.f_grade_N = mass_kg * G_MPS2 * math.sin(alpha)
        self.f_roll_N = vehicle.rolling_coeff * mass_kg * G_MPS2 * math.cos(alpha)
        self.k_aero = vehicle.drag_coeff * vehicle.frontal_area_m2 / 21.15  # N per (km/h)^2
        self.inertia_kg = vehicle.rotating_mass_factor * mass_kg
        self.v_mps = 0.0
        self._rpm_per_mps = vehicle.final_drive_ratio / vehicle.wheel_radius_m * 30.0 / math.pi

    def shaft_rpm(self) -> float:
        return self.v_mps * self._rpm_per_mps

    def drive_force_N(self, shaft_trq_Nm: float) -> float:
        """Eq. 15; driveline losses on the way to the wheels, and back when braking."""
        f = shaft_trq_Nm * self.p.final_drive_ratio / self.p.wheel_radius_m
        return f * self.p.driveline_eff if f >= 0.0 else f / self.p.driveline_eff

    def road_load_N(self, v_mps: float) -> float:
        v_kmh = v_mps * 3.6
        return self.f_roll_N + self.f_grade_N + self.k_aero * v_kmh * v_kmh

    def step(self, shaft_trq_Nm: float, brake_wheel_Nm: float, dt_s: float) -> float:
        """Advance one step; returns the acceleration. Friction and rolling resistance
        only oppose motion: at rest they hold the bus unless the drive force wins."""
        f_drive = self.drive_force_N(shaft_trq_Nm)
        f_brake = max(brake_wheel_Nm, 0.0) / self.p.wheel_radius_m
        v = self.v_mps
        if v <= 0.0:
            net = f_drive - self.f_grade_N
            resist = self.f_roll_N + f_brake
            if abs(net) <= resist:
                self.v_mps = 0.0
                return 0.0
            net -= math.copysign(resist, net)
        else:
            net = f_drive - self.road_load_N(v) - f_brake
        a = net / self.inertia_kg
        self.v_mps = max(0.0, v + a * dt_s)  # no reversing: the bus stops
        return a
