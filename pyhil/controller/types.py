"""The controller's enumerations, flags and error codes, as the C core defines them
(firmware/vcu_c/core/vcu_core.h, vcu_calib.h, vcu_safety.h)."""

from __future__ import annotations

from enum import IntEnum


class EnergyMode(IntEnum):
    EV = 0
    CD = 1
    CS = 2


class WorkMode(IntEnum):
    SAFE = 0
    PURE_ELECTRIC = 1
    REGEN_LOW = 2
    SERIES = 3
    REGEN_HIGH = 4
    ENGINE_DIRECT = 5
    ENGINE_DIRECT_CHARGE = 6
    PARALLEL = 7
    FRICTION_BRAKE = 8


class SeriesSub(IntEnum):
    NONE = 0
    APU_DIRECT = 1
    APU_CHARGE = 2
    APU_PLUS_BATT = 3


class Src(IntEnum):
    PEDAL = 1 << 0
    SPEED = 1 << 1
    TM = 1 << 2
    TM_LIM = 1 << 3
    ISG = 1 << 4
    ISG_LIM = 1 << 5
    ENG = 1 << 6
    BMS = 1 << 7
    BMS_LIM = 1 << 8


SRC_ALL = 0x1FF


class Fault(IntEnum):
    PEDAL_LOST = 1 << 0
    SPEED_LOST = 1 << 1
    TM_LOST = 1 << 2
    TM_LIM_LOST = 1 << 3
    ISG_LOST = 1 << 4
    ISG_LIM_LOST = 1 << 5
    ENG_LOST = 1 << 6
    BMS_LOST = 1 << 7
    BMS_LIM_LOST = 1 << 8
    PEDAL_BOTH = 1 << 9
    SOC_JUMP = 1 << 10
    SPEED_IMPLAUSIBLE = 1 << 11
    SIGNAL_RANGE = 1 << 12
    TORQUE_MON = 1 << 13
    ENG_SPEED_IMPLAUSIBLE = 1 << 14
    SAFE_STOP = 1 << 15
    ACC_RANGE = 1 << 16
    DRIVER_RELEASE = 1 << 17
    SAFETY_CLAMP = 1 << 18


# Safety rules, in the order of vcu_t.safety.hits (firmware/vcu_c/core/vcu_safety.h).
SAFETY_RULES = ("brake_priority", "friction", "direction", "engine_speed", "driver", "limits", "battery",
                "rate", "fallback")


# Error codes (firmware/vcu_c/core/vcu_calib.h).
VCU_OK, VCU_ERR_ARG, VCU_ERR_CALIB, VCU_ERR_STATE, VCU_ERR_REJECTED = 0, -1, -2, -3, -4
