/* The default calibration and the check every calibration passes before it runs. */
#include "vcu_calib.h"

#include <stddef.h>

#include "gen/vcu_maps_gen.h"

const vcu_calib_t vcu_calib_default = {
    .soc_cd_c01pct = 6500u,
    .soc_cs_c01pct = 3000u,
    .soc_cs_margin_c01pct = 100u,
    .v_clutch_on_c01kmh = 4200u,
    .v_clutch_off_c01kmh = 3800u,
    .v_clutch_regen_min_c01kmh = 2000u,
    .eng_spd_min_rpm = VCU_MAP_ENG_SPD_MIN_RPM,
    .eng_spd_max_rpm = VCU_MAP_ENG_SPD_MAX_RPM,
    .brk_trq_max_Nm = 6700,
    .pedal_deadband_pml = 5u,
    .td_slew_dNm_per_step = 1000,
    .regen_v_min_c01kmh = 300u,
    .regen_v_full_c01kmh = 800u,
    .regen_pedal_fade_start_pml = 600u,
    .regen_pedal_fade_end_pml = 900u,
    .regen_trq_max_dNm = 12000,
    .apu_pwr_min_hW = VCU_MAP_APU_PWR_MIN_HW,
    .apu_pwr_max_hW = VCU_MAP_APU_PWR_MAX_HW,
    .cs_charge_pwr_hW = 200u,
    .eta_elec_pct = 90u,
    .aux_pwr_hW = 30u,
    .rx_timeout_cycles = 3u,
    .e2e_max_counter_step = 3u,
    .e2e_fault_frames = 3u,
    .pedal_both_pml = 50u,
    .soc_jump_max_c01pct = 200u,
    .soc_jump_confirm_frames = 5u,
    .spd_plaus_c01kmh = 500u,
    .spd_plaus_steps = 10u,
    .charge_spd_max_c01kmh = 50u,
    .regen_spd_min_rpm = 30,
    .clutch_hold_min_rpm = 500,
    .eng_spd_plaus_rpm = 150u,
    .eng_spd_plaus_steps = 10u,
    .drive_rate_max_dNm_per_step = 1500,
    .trq_mon_tol_dNm = 500u,
    .trq_mon_tol_pct = 10u,
    .trq_mon_steps = 10u,
    .bms_pwr_tol_hW = 5u,
    .bms_pwr_tol_pct = 3u,
};

typedef struct {
    uint8_t ok;
    const char *rule;
} calib_rule_t;

#define CALIB_RULES 24u

/* Each rule keeps a division, a table read or an integer range of the core sound, or
 * a hysteresis the right way round (docs/calibration.md). */
static void calib_rules(const vcu_calib_t *c, calib_rule_t r[CALIB_RULES])
{
    const calib_rule_t rules[CALIB_RULES] = {
        {(uint8_t)((c->soc_cs_c01pct < c->soc_cd_c01pct) && (c->soc_cd_c01pct <= 10000u)),
         "soc_cs_c01pct < soc_cd_c01pct <= 10000"},
        {(uint8_t)((uint32_t)c->soc_cs_c01pct + c->soc_cs_margin_c01pct < c->soc_cd_c01pct),
         "soc_cs_c01pct + soc_cs_margin_c01pct < soc_cd_c01pct"},
        {(uint8_t)(c->v_clutch_off_c01kmh <= c->v_clutch_on_c01kmh),
         "v_clutch_off_c01kmh <= v_clutch_on_c01kmh"},
        {(uint8_t)(c->v_clutch_regen_min_c01kmh <= c->v_clutch_off_c01kmh),
         "v_clutch_regen_min_c01kmh <= v_clutch_off_c01kmh"},
        {(uint8_t)((c->eng_spd_min_rpm > 0) && (c->eng_spd_min_rpm < c->eng_spd_max_rpm)),
         "0 < eng_spd_min_rpm < eng_spd_max_rpm"},
        {(uint8_t)(c->brk_trq_max_Nm > 0), "brk_trq_max_Nm > 0"},
        {(uint8_t)(c->pedal_deadband_pml < c->pedal_both_pml), "pedal_deadband_pml < pedal_both_pml"},
        {(uint8_t)(c->pedal_both_pml < 1000u), "pedal_both_pml < 1000"},
        {(uint8_t)(c->td_slew_dNm_per_step > 0), "td_slew_dNm_per_step > 0"},
        {(uint8_t)(c->regen_v_min_c01kmh < c->regen_v_full_c01kmh),
         "regen_v_min_c01kmh < regen_v_full_c01kmh"},
        {(uint8_t)((c->regen_pedal_fade_start_pml < c->regen_pedal_fade_end_pml) &&
                   (c->regen_pedal_fade_end_pml <= 1000u)),
         "regen_pedal_fade_start_pml < regen_pedal_fade_end_pml <= 1000"},
        {(uint8_t)(c->regen_trq_max_dNm >= 0), "regen_trq_max_dNm >= 0"},
        {(uint8_t)((c->apu_pwr_min_hW > 0u) && (c->apu_pwr_min_hW <= c->apu_pwr_max_hW)),
         "0 < apu_pwr_min_hW <= apu_pwr_max_hW"},
        {(uint8_t)((c->eta_elec_pct >= 50u) && (c->eta_elec_pct <= 100u)), "50 <= eta_elec_pct <= 100"},
        {(uint8_t)(c->rx_timeout_cycles >= 1u), "rx_timeout_cycles >= 1"},
        {(uint8_t)((c->e2e_max_counter_step >= 1u) && (c->e2e_max_counter_step <= 14u)),
         "1 <= e2e_max_counter_step <= 14"},
        {(uint8_t)((c->e2e_fault_frames >= 1u) && (c->e2e_fault_frames < 255u)),
         "1 <= e2e_fault_frames < 255"},
        {(uint8_t)((c->soc_jump_confirm_frames >= 1u) && (c->spd_plaus_steps >= 1u) &&
                   (c->eng_spd_plaus_steps >= 1u) && (c->trq_mon_steps >= 1u)),
         "debounce counts (soc_jump_confirm_frames, spd_plaus_steps, eng_spd_plaus_steps, trq_mon_steps) >= "
         "1"},
        {(uint8_t)(c->regen_spd_min_rpm >= 0), "regen_spd_min_rpm >= 0"},
        {(uint8_t)((c->clutch_hold_min_rpm >= 0) && (c->clutch_hold_min_rpm <= c->eng_spd_min_rpm)),
         "0 <= clutch_hold_min_rpm <= eng_spd_min_rpm"},
        {(uint8_t)(c->drive_rate_max_dNm_per_step > 0), "drive_rate_max_dNm_per_step > 0"},
        {(uint8_t)((c->trq_mon_tol_pct <= 100u) && (c->bms_pwr_tol_pct <= 100u)),
         "trq_mon_tol_pct <= 100 and bms_pwr_tol_pct <= 100"},
        {(uint8_t)(c->charge_spd_max_c01kmh <= c->regen_v_min_c01kmh),
         "charge_spd_max_c01kmh <= regen_v_min_c01kmh"},
        {(uint8_t)(c->eng_spd_plaus_rpm > 0u), "eng_spd_plaus_rpm > 0"},
    };
    for (uint32_t i = 0u; i < CALIB_RULES; i++) {
        r[i] = rules[i];
    }
}

/* Index of the first rule the calibration breaks; CALIB_RULES when none. */
static uint32_t first_broken(const vcu_calib_t *cal)
{
    calib_rule_t r[CALIB_RULES];
    calib_rules(cal, r);
    uint32_t i = 0u;
    while ((i < CALIB_RULES) && (r[i].ok != 0u)) {
        i++;
    }
    return i;
}

const char *vcu_calib_problem(const vcu_calib_t *cal)
{
    const char *why = "";
    if (cal == NULL) {
        why = "no calibration (NULL)";
    } else {
        calib_rule_t r[CALIB_RULES];
        calib_rules(cal, r);
        const uint32_t i = first_broken(cal);
        if (i < CALIB_RULES) {
            why = r[i].rule;
        }
    }
    return why;
}

int32_t vcu_calib_check(const vcu_calib_t *cal)
{
    if (cal == NULL) {
        return VCU_ERR_ARG;
    }
    return (first_broken(cal) == CALIB_RULES) ? VCU_OK : VCU_ERR_CALIB;
}
