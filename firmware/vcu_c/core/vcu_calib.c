/* The default calibration and the check every calibration passes before it runs. */
#include "vcu_calib.h"

#include <stddef.h>

#include "gen/vcu_maps_gen.h"

/* eng_spd_max_rpm's distance at the least to the full-load map's end. */
#define ENG_MAP_END_MARGIN_RPM 50

const vcu_calib_t vcu_calib_default = {
    .soc_cd_c01pct = 6500u,
    .soc_cs_c01pct = 3000u,
    .soc_cs_margin_c01pct = 100u,
    .v_clutch_on_c01kmh = 4200u,
    .v_clutch_off_c01kmh = 3800u,
    .v_clutch_regen_min_c01kmh = 2000u,
    .eng_spd_min_rpm = VCU_MAP_ENG_SPD_MIN_RPM,
    /* 50 rpm inside the full-load map's end: beyond it the engine gives no torque
     * (the plant's neither), and the shaft speed arrives a step late and in whole rpm.
     * At the end itself a bus cruising at 70 km/h ran its clutched engine on and off,
     * and torque monitoring stopped it (new-user trial). */
    .eng_spd_max_rpm = VCU_MAP_ENG_SPD_MAX_RPM - ENG_MAP_END_MARGIN_RPM, /* the envelope's edge */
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

#define CALIB_RULES 38u

/* The closing window's width the check keeps: from the speeds closing needs to
 * VCU_CLUTCH_RECLOSE_BAND_RPM below eng_spd_max_rpm, at least that band wide. */
#define CLUTCH_WINDOW_MIN_RPM (2 * VCU_CLUTCH_RECLOSE_BAND_RPM)

/* The shaft's speed at v_clutch_on_c01kmh, whole rpm rounded down (<= 19,968 rpm). */
static int32_t clutch_on_shaft_rpm(const vcu_calib_t *c)
{
    const uint32_t rpm = ((uint32_t)c->v_clutch_on_c01kmh * (uint32_t)VCU_MAP_RPM_PER_KMH_X1000) / 100000u;
    return (int32_t)rpm;
}

/* The engine full-load map's speed range: R4 and R6 judge engine torque by it, and it
 * holds its end values outside (vcu_lut), so it describes nothing beyond them. */
static int16_t eng_map_first_rpm(void)
{
    return vcu_map_eng_full.x[0];
}

static int16_t eng_map_last_rpm(void)
{
    return vcu_map_eng_full.x[vcu_map_eng_full.n - 1u];
}

/* Each rule keeps a division, a table read or an integer range of the core sound, or
 * a hysteresis the right way round; the safety envelope after them keeps every rule of
 * the safety layer and of the input supervision in force (docs/calibration.md, "Safety
 * envelope", gives each bound and why). Each message names the field it bounds. */
static void calib_rules(const vcu_calib_t *c, calib_rule_t r[CALIB_RULES])
{
    const calib_rule_t rules[CALIB_RULES] = {
        {(uint8_t)((c->soc_cs_c01pct < c->soc_cd_c01pct) && (c->soc_cd_c01pct <= 10000u)),
         "soc_cs_c01pct < soc_cd_c01pct <= 10000"},
        {(uint8_t)((uint32_t)c->soc_cs_c01pct + c->soc_cs_margin_c01pct < c->soc_cd_c01pct),
         "soc_cs_c01pct + soc_cs_margin_c01pct < soc_cd_c01pct"},
        /* At least 1 km/h of hysteresis: with none a wheel speed moving by 0.01 km/h
         * around the clutch-on speed switched the clutch every task (third review). */
        {(uint8_t)((uint32_t)c->v_clutch_off_c01kmh + 100u <= c->v_clutch_on_c01kmh),
         "v_clutch_off_c01kmh + 100 <= v_clutch_on_c01kmh"},
        {(uint8_t)(c->v_clutch_regen_min_c01kmh <= c->v_clutch_off_c01kmh),
         "v_clutch_regen_min_c01kmh <= v_clutch_off_c01kmh"},
        /* The clutch closes only at shaft speeds from eng_spd_min_rpm and from the one at
         * v_clutch_on_c01kmh up to 100 rpm below eng_spd_max_rpm: a window narrower
         * than that band would never, or hardly ever, close it (a bus in series mode
         * alone, its calibration saying otherwise). */
        {(uint8_t)((int32_t)c->eng_spd_min_rpm + CLUTCH_WINDOW_MIN_RPM <= (int32_t)c->eng_spd_max_rpm),
         "eng_spd_min_rpm + 200 <= eng_spd_max_rpm"},
        {(uint8_t)(clutch_on_shaft_rpm(c) + CLUTCH_WINDOW_MIN_RPM <= (int32_t)c->eng_spd_max_rpm),
         "eng_spd_max_rpm >= v_clutch_on_c01kmh rpm + 200"},
        {(uint8_t)(c->pedal_deadband_pml < c->pedal_both_pml), "pedal_deadband_pml < pedal_both_pml"},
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
        {(uint8_t)(c->charge_spd_max_c01kmh <= c->regen_v_min_c01kmh),
         "charge_spd_max_c01kmh <= regen_v_min_c01kmh"},

        /* Safety envelope. R1, R2, R5: a pedal up to the deadband counts as released; 2 %
         * is beyond any sensor offset. The brake override must act on a light touch. */
        {(uint8_t)(c->pedal_deadband_pml <= 20u), "pedal_deadband_pml <= 20"},
        {(uint8_t)(c->pedal_both_pml <= 100u), "pedal_both_pml <= 100"},
        /* R2: a 13 t bus must brake hard: full pedal asks 5.0 m/s2 at the least (UN
         * R13's service-brake figure for buses) at the full load of 13.1 t:
         * 5700 Nm x 5.33 / 0.464 m / 13100 kg. */
        {(uint8_t)(c->brk_trq_max_Nm >= 5700), "brk_trq_max_Nm >= 5700"},
        /* R3: regeneration only moving forward; above 10 km/h it would cut the
         * regeneration of normal braking (friction takes it: a typo, not a tuning). */
        {(uint8_t)((c->regen_spd_min_rpm >= 0) && (c->regen_spd_min_rpm <= 300)),
         "0 <= regen_spd_min_rpm <= 300"},
        /* R4, R6: the engine only within its full-load map, its maximum 50 rpm inside
         * the end (the shaft speed arrives a step late and in whole rpm: at the end
         * itself a bus cruising at 70 km/h lost its drive); a closed clutch opens
         * before the shaft drags the engine far below its 650 rpm idle. */
        {(uint8_t)(c->eng_spd_min_rpm >= eng_map_first_rpm()), "eng_spd_min_rpm >= full-load map start"},
        {(uint8_t)((int32_t)c->eng_spd_max_rpm <= (int32_t)eng_map_last_rpm() - ENG_MAP_END_MARGIN_RPM),
         "eng_spd_max_rpm <= full-load map end - 50"},
        {(uint8_t)((c->clutch_hold_min_rpm >= 300) && (c->clutch_hold_min_rpm <= c->eng_spd_min_rpm)),
         "300 <= clutch_hold_min_rpm <= eng_spd_min_rpm"},
        /* R4b: clutched, engine and shaft speed within 300 rpm, found in 250 ms. */
        {(uint8_t)((c->eng_spd_plaus_rpm > 0u) && (c->eng_spd_plaus_rpm <= 300u)),
         "0 < eng_spd_plaus_rpm <= 300"},
        {(uint8_t)((c->eng_spd_plaus_steps >= 1u) && (c->eng_spd_plaus_steps <= 25u)),
         "1 <= eng_spd_plaus_steps <= 25"},
        /* R7: the margin covers the power estimate's error, no more; the auxiliary
         * load is added to the charge allowance, so it is bounded by the largest real
         * one (air compressor, steering pump, heating and air conditioning). */
        {(uint8_t)(c->bms_pwr_tol_hW <= 20u), "bms_pwr_tol_hW <= 20"},
        {(uint8_t)(c->bms_pwr_tol_pct <= 10u), "bms_pwr_tol_pct <= 10"},
        {(uint8_t)(c->aux_pwr_hW <= 100u), "aux_pwr_hW <= 100"},
        /* R8: at most twice the demand filter's 100 Nm per step. */
        {(uint8_t)((c->drive_rate_max_dNm_per_step > 0) && (c->drive_rate_max_dNm_per_step <= 2000)),
         "0 < drive_rate_max_dNm_per_step <= 2000"},
        /* Torque monitoring: a machine 100 Nm + 25 % off its command is found in 250 ms. */
        {(uint8_t)(c->trq_mon_tol_dNm <= 1000u), "trq_mon_tol_dNm <= 1000"},
        {(uint8_t)(c->trq_mon_tol_pct <= 25u), "trq_mon_tol_pct <= 25"},
        {(uint8_t)((c->trq_mon_steps >= 1u) && (c->trq_mon_steps <= 25u)), "1 <= trq_mon_steps <= 25"},
        /* Input supervision: a source lost within 5 cycles (50 ms for the pedal), and
         * not at 1 (a frame one tick late would be a safe stop, and the next frame
         * only a reference: two tasks lost, third review); the
         * alive counter may skip two frames (AUTOSAR E2E practice: at 14 only a repeat
         * and one step back were refused); a run of bad frames loses the source by the
         * timeout anyway, 10 is twice the longest; a wrong wheel speed is replaced
         * within 500 ms, a real SoC step taken within 1 s (BMS_Status: 20 ms). */
        {(uint8_t)((c->rx_timeout_cycles >= 2u) && (c->rx_timeout_cycles <= 5u)),
         "2 <= rx_timeout_cycles <= 5"},
        {(uint8_t)((c->e2e_max_counter_step >= 1u) && (c->e2e_max_counter_step <= 3u)),
         "1 <= e2e_max_counter_step <= 3"},
        {(uint8_t)((c->e2e_fault_frames >= 1u) && (c->e2e_fault_frames <= 10u)),
         "1 <= e2e_fault_frames <= 10"},
        {(uint8_t)((c->spd_plaus_steps >= 1u) && (c->spd_plaus_steps <= 50u)), "1 <= spd_plaus_steps <= 50"},
        {(uint8_t)((c->soc_jump_confirm_frames >= 1u) && (c->soc_jump_confirm_frames <= 50u)),
         "1 <= soc_jump_confirm_frames <= 50"},
        /* ... and none of these checks can be switched off: a wheel speed 10 km/h off
         * the motor's is wrong, a SoC step of 10 % between two BMS_Status frames (20 ms)
         * is no measurement, and a plug-in charge event needs the bus at a standstill
         * (1 km/h covers the wheel speed's noise), not below 600 km/h. */
        {(uint8_t)((c->spd_plaus_c01kmh > 0u) && (c->spd_plaus_c01kmh <= 1000u)),
         "0 < spd_plaus_c01kmh <= 1000"},
        {(uint8_t)((c->soc_jump_max_c01pct > 0u) && (c->soc_jump_max_c01pct <= 1000u)),
         "0 < soc_jump_max_c01pct <= 1000"},
        {(uint8_t)(c->charge_spd_max_c01kmh <= 100u), "charge_spd_max_c01kmh <= 100"},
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
