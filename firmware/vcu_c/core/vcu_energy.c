/* Energy mode, clutch and driver demand. */
#include "vcu_core.h"
#include "vcu_fxp.h"
#include "gen/vcu_maps_gen.h"
#include "vcu_rules.h"

uint8_t vcu_energy_initial(uint16_t soc_c01pct, const vcu_calib_t *cal)
{
    if (soc_c01pct > cal->soc_cd_c01pct) {
        return (uint8_t)VCU_EM_EV;
    }
    return (soc_c01pct < cal->soc_cs_c01pct) ? (uint8_t)VCU_EM_CS : (uint8_t)VCU_EM_CD;
}

uint8_t vcu_energy_next(uint8_t mode, uint16_t soc_c01pct, uint8_t charge_event, const vcu_calib_t *cal)
{
    if (charge_event != 0u) {
        return vcu_energy_initial(soc_c01pct, cal);
    }
    const uint32_t cs_exit = (uint32_t)cal->soc_cs_c01pct + cal->soc_cs_margin_c01pct;
    switch (mode) {
    case VCU_EM_EV:
        /* Leaving EV is for the rest of the trip; CS may follow at once. */
        if (soc_c01pct <= cal->soc_cd_c01pct) {
            return (soc_c01pct < cal->soc_cs_c01pct) ? (uint8_t)VCU_EM_CS : (uint8_t)VCU_EM_CD;
        }
        return (uint8_t)VCU_EM_EV;
    case VCU_EM_CD:
        return (soc_c01pct < cal->soc_cs_c01pct) ? (uint8_t)VCU_EM_CS : (uint8_t)VCU_EM_CD;
    default:
        return (soc_c01pct > cs_exit) ? (uint8_t)VCU_EM_CD : (uint8_t)VCU_EM_CS;
    }
}

uint8_t vcu_clutch_next(uint8_t closed, uint8_t engine_allowed, uint16_t v_c01kmh, int32_t shaft_rpm,
                        uint8_t braking, const vcu_calib_t *cal)
{
    const int32_t shaft_abs_rpm = vcu_abs_i32(shaft_rpm);
    if ((engine_allowed == 0u) || (shaft_abs_rpm > cal->eng_spd_max_rpm)) {
        return 0u;
    }
    if (closed != 0u) {
        const uint8_t hold_for_regen =
            (uint8_t)((braking != 0u) && (v_c01kmh >= cal->v_clutch_regen_min_c01kmh));
        return (uint8_t)((v_c01kmh >= cal->v_clutch_off_c01kmh) || (hold_for_regen != 0u));
    }
    /* It closes only VCU_CLUTCH_RECLOSE_BAND_RPM below the engine's maximum, where it
     * opens: a bus cruising at that speed does not switch the clutch every step. */
    return (uint8_t)((v_c01kmh >= cal->v_clutch_on_c01kmh) &&
                     (shaft_abs_rpm <= ((int32_t)cal->eng_spd_max_rpm - VCU_CLUTCH_RECLOSE_BAND_RPM)));
}

int32_t vcu_demand_dNm(uint16_t acc_pml, uint16_t brk_pml, int32_t shaft_rpm, const vcu_calib_t *cal)
{
    if (brk_pml > cal->pedal_deadband_pml) {
        return -(int32_t)(((int32_t)brk_pml * cal->brk_trq_max_Nm) / 100);
    }
    if (acc_pml > cal->pedal_deadband_pml) {
        /* Ttot(n): the drive motor's peak torque at the shaft speed. */
        const int32_t ttot_dNm = vcu_lut(&vcu_map_tm_max, vcu_abs_i32(shaft_rpm));
        return (int32_t)(((int32_t)acc_pml * ttot_dNm) / 1000);
    }
    return 0;
}
