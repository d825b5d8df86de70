/* The torque split of sections 4.1-4.3 and Table 2.
 *
 * Sign convention: torques at each machine's shaft, motoring positive. The engine and
 * the ISG share a shaft; with the clutch closed it is the drive motor's shaft too.
 */
#include "vcu_core.h"
#include "vcu_fxp.h"
#include "gen/vcu_maps_gen.h"
#include "vcu_rules.h"

/* Electric power a machine draws (> 0) or gives (< 0) for a shaft torque and speed. */
static int32_t elec_power_W(int32_t trq_dNm, int32_t spd_rpm, const vcu_calib_t *cal)
{
    const int32_t mech_W = vcu_power_W(trq_dNm, vcu_abs_i32(spd_rpm));
    return (mech_W > 0) ? vcu_muldiv(mech_W, 100, cal->eta_elec_pct)
                        : vcu_muldiv(mech_W, cal->eta_elec_pct, 100);
}

/* Largest torque whose electric power is at most p_W: drawn when motoring (the machine
 * needs p * eta of it as shaft power), given when generating (shaft power p / eta).
 * No power, no torque; at standstill no power flows, so only the cap applies. */
static int32_t trq_for_power_dNm(int32_t p_W, int32_t spd_rpm, int32_t cap_dNm, uint8_t generating,
                                 const vcu_calib_t *cal)
{
    if (p_W <= 0) {
        return 0;
    }
    const int32_t n = vcu_abs_i32(spd_rpm);
    if (n == 0) {
        return cap_dNm;
    }
    const int32_t mech_W = (generating != 0u) ? vcu_muldiv(p_W, 100, cal->eta_elec_pct)
                                              : vcu_muldiv(p_W, cal->eta_elec_pct, 100);
    return vcu_min_i32(cap_dNm, vcu_trq_from_power_dNm(mech_W, n));
}

static int32_t trq_for_draw_dNm(int32_t p_W, int32_t spd_rpm, int32_t cap_dNm, const vcu_calib_t *cal)
{
    return trq_for_power_dNm(p_W, spd_rpm, cap_dNm, 0u, cal);
}

static int32_t trq_for_charge_dNm(int32_t p_W, int32_t spd_rpm, int32_t cap_dNm, const vcu_calib_t *cal)
{
    return trq_for_power_dNm(p_W, spd_rpm, cap_dNm, 1u, cal);
}

static int32_t tm_cap_dNm(const vcu_split_in_t *in, int32_t reported_dNm)
{
    return vcu_max_i32(0, vcu_min_i32(reported_dNm, vcu_lut(&vcu_map_tm_max, vcu_abs_i32(in->shaft_rpm))));
}

static int32_t isg_gen_cap_dNm(const vcu_split_in_t *in, int32_t spd_rpm)
{
    return vcu_max_i32(0, vcu_min_i32(in->isg_gen_max_dNm, vcu_lut(&vcu_map_isg_max, vcu_abs_i32(spd_rpm))));
}

/* Drive motor alone: the demand within its curve and the discharge limit. */
static void drive_electric(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    const int32_t cap =
        trq_for_draw_dNm(in->p_dis_max_W, in->shaft_rpm, tm_cap_dNm(in, in->tm_mot_max_dNm), cal);
    out->tm_dNm = vcu_min_i32(in->td_dNm, cap);
    out->work_mode = (uint8_t)VCU_WM_PURE_ELECTRIC;
}

/* Clutch closed, 4.2 (also CS at 30-31 %): below / inside / above [Te_min, Te_max]. */
static void drive_high_speed(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    const int32_t n = in->shaft_rpm;
    const int32_t te_min = vcu_lut(&vcu_map_eng_te_min, n);
    const int32_t te_max = vcu_lut(&vcu_map_eng_te_max, n);
    if (in->td_dNm < te_min) {
        drive_electric(in, cal, out);
    } else if (in->td_dNm <= te_max) {
        out->eng_dNm = in->td_dNm;
        out->work_mode = (uint8_t)VCU_WM_ENGINE_DIRECT;
    } else {
        const int32_t cap = trq_for_draw_dNm(in->p_dis_max_W, n, tm_cap_dNm(in, in->tm_mot_max_dNm), cal);
        out->tm_dNm = vcu_min_i32(in->td_dNm - te_max, cap);
        /* Driving priority: what the motor cannot give, the engine adds up to full load. */
        out->eng_dNm = vcu_min_i32(vcu_sub_sat(in->td_dNm, out->tm_dNm), vcu_lut(&vcu_map_eng_full, n));
        out->eng_dNm = vcu_max_i32(out->eng_dNm, te_max);
        out->work_mode = (out->tm_dNm > 0) ? (uint8_t)VCU_WM_PARALLEL : (uint8_t)VCU_WM_ENGINE_DIRECT;
    }
}

/* Clutch closed, CS at or below SoC_CS (the paper's 29-30 % band): charge. */
static void drive_high_speed_charge(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    const int32_t n = in->shaft_rpm;
    const int32_t te_min = vcu_lut(&vcu_map_eng_te_min, n);
    const int32_t te_max = vcu_lut(&vcu_map_eng_te_max, n);
    if (in->td_dNm > te_max) {
        /* Engine at its upper limit, motor out (4.3); above it only for driving priority. */
        out->eng_dNm = vcu_min_i32(in->td_dNm, vcu_lut(&vcu_map_eng_full, n));
        out->work_mode = (uint8_t)VCU_WM_ENGINE_DIRECT;
        return;
    }
    const int32_t t_chg = trq_for_charge_dNm((int32_t)cal->cs_charge_pwr_hW * 100, n, INT32_MAX, cal);
    const int32_t target = vcu_clamp_i32(vcu_add_sat(in->td_dNm, t_chg), te_min, te_max);
    const int32_t isg_cap = trq_for_charge_dNm(in->p_chg_max_W, n, isg_gen_cap_dNm(in, n), cal);
    const int32_t isg_mag = vcu_min_i32(target - in->td_dNm, isg_cap);
    const int32_t eng = in->td_dNm + isg_mag;
    if (eng < te_min) {
        /* The ISG cannot absorb enough to keep the engine in its area. */
        drive_high_speed(in, cal, out);
        return;
    }
    out->eng_dNm = eng;
    out->isg_dNm = -isg_mag;
    out->work_mode = (isg_mag > 0) ? (uint8_t)VCU_WM_ENGINE_DIRECT_CHARGE : (uint8_t)VCU_WM_ENGINE_DIRECT;
}

/* APU electric power by the rules of 4.3 for a motor draw p_dem_W. */
static int32_t apu_power_W(int32_t p_dem_W, uint8_t charge_band, const vcu_calib_t *cal, uint8_t *sub)
{
    const int32_t p_min = (int32_t)cal->apu_pwr_min_hW * 100;
    const int32_t p_max = (int32_t)cal->apu_pwr_max_hW * 100;
    if (p_dem_W > p_max) {
        *sub = (uint8_t)VCU_SS_APU_PLUS_BATT;
        return p_max;
    }
    if (p_dem_W >= p_min) {
        *sub = (charge_band != 0u) ? (uint8_t)VCU_SS_APU_CHARGE : (uint8_t)VCU_SS_APU_DIRECT;
        return (charge_band != 0u) ? p_max : p_dem_W;
    }
    *sub = (uint8_t)VCU_SS_APU_CHARGE;
    return p_min;
}

/* Clutch open in CS: series hybrid, the APU (engine + ISG) feeding the drive motor. */
static void drive_series(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    const uint8_t charge_band = (uint8_t)(in->soc_c01pct <= cal->soc_cs_c01pct);
    int32_t tm = vcu_min_i32(in->td_dNm, tm_cap_dNm(in, in->tm_mot_max_dNm));
    const int32_t p_dem = elec_power_W(tm, in->shaft_rpm, cal);
    uint8_t sub = (uint8_t)VCU_SS_NONE;
    int32_t p_apu = apu_power_W(p_dem, charge_band, cal, &sub);
    /* Charge limit: the APU gives way first (never below its lower limit). */
    if (p_apu - p_dem > in->p_chg_max_W) {
        p_apu = vcu_add_sat(p_dem, in->p_chg_max_W);
        sub = (p_apu > p_dem) ? (uint8_t)VCU_SS_APU_CHARGE : (uint8_t)VCU_SS_APU_DIRECT;
    }
    const int32_t p_hw = p_apu / 100;
    const int32_t spd = vcu_lut(&vcu_map_apu_spd, p_hw);
    const int32_t eng = vcu_lut(&vcu_map_apu_trq, p_hw);
    if ((p_apu < (int32_t)cal->apu_pwr_min_hW * 100) || (eng > isg_gen_cap_dNm(in, spd))) {
        drive_electric(in, cal, out);
        return;
    }
    /* Discharge limit: the motor gets the APU's power plus what the battery may give. */
    tm = vcu_min_i32(tm, trq_for_draw_dNm(vcu_add_sat(p_apu, in->p_dis_max_W), in->shaft_rpm, tm, cal));
    out->tm_dNm = tm;
    out->eng_dNm = eng;
    out->isg_dNm = -eng;
    out->apu_spd_rpm = spd;
    out->work_mode = (uint8_t)VCU_WM_SERIES;
    out->series_sub = sub;
}

/* Braking: regenerative torque within the motor, the battery and braking stability;
 * friction brakes the rest. */
static void brake(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    const int32_t demand = vcu_neg_sat(in->td_dNm);
    int32_t regen = 0;
    if ((in->energy_mode != (uint8_t)VCU_EM_EV) && (in->v_c01kmh > cal->regen_v_min_c01kmh)) {
        regen = demand;
        if (in->v_c01kmh < cal->regen_v_full_c01kmh) {
            regen = vcu_muldiv(regen, (int32_t)in->v_c01kmh - (int32_t)cal->regen_v_min_c01kmh,
                               (int32_t)cal->regen_v_full_c01kmh - (int32_t)cal->regen_v_min_c01kmh);
        }
        if (in->brk_pml >= cal->regen_pedal_fade_end_pml) {
            regen = 0;
        } else if (in->brk_pml > cal->regen_pedal_fade_start_pml) {
            regen =
                vcu_muldiv(regen, (int32_t)cal->regen_pedal_fade_end_pml - (int32_t)in->brk_pml,
                           (int32_t)cal->regen_pedal_fade_end_pml - (int32_t)cal->regen_pedal_fade_start_pml);
        } else {
            /* light braking: the full regenerative share */
        }
        const int32_t cap = vcu_min_i32(tm_cap_dNm(in, in->tm_gen_max_dNm), cal->regen_trq_max_dNm);
        regen = vcu_min_i32(regen, trq_for_charge_dNm(in->p_chg_max_W, in->shaft_rpm, cap, cal));
        regen = vcu_max_i32(regen, 0);
    }
    out->tm_dNm = -regen;
    /* Friction covers what regeneration does not deliver yet (the motor lags its
     * command by a step or two) or at all. */
    out->brk_fric_shaft_dNm = vcu_sub_sat(demand, vcu_min_i32(regen, in->regen_act_dNm));
    if (regen > 0) {
        out->work_mode = (in->clutch_closed != 0u) ? (uint8_t)VCU_WM_REGEN_HIGH : (uint8_t)VCU_WM_REGEN_LOW;
    } else {
        out->work_mode = (uint8_t)VCU_WM_FRICTION_BRAKE;
    }
}

/* Series with the engine not yet turning at its minimum speed: the ISG spins it up to
 * the set-point first (eng_on, no fuel), the drive motor runs on the battery alone. */
static void series_start(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    const int32_t spd = out->apu_spd_rpm;
    *out = (vcu_split_t){0};
    drive_electric(in, cal, out);
    out->apu_spd_rpm = spd;
    out->eng_on = 1u;
}

void vcu_split(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out)
{
    *out = (vcu_split_t){0};
    /* The engine takes torque only once the ECU confirms it turns fast enough. */
    const uint8_t eng_turning = (uint8_t)(in->eng_rpm >= cal->eng_spd_min_rpm);
    const uint8_t engine_on_shaft = (uint8_t)((in->clutch_closed != 0u) && (in->engine_allowed != 0u) &&
                                              (in->shaft_rpm >= cal->eng_spd_min_rpm) && (eng_turning != 0u));
    if (in->td_dNm < 0) {
        brake(in, cal, out);
    } else if (in->energy_mode == (uint8_t)VCU_EM_EV) {
        drive_electric(in, cal, out);
    } else if (in->energy_mode == (uint8_t)VCU_EM_CD) {
        if (engine_on_shaft != 0u) {
            drive_high_speed(in, cal, out);
        } else {
            drive_electric(in, cal, out);
        }
    } else if (engine_on_shaft != 0u) {
        if (in->soc_c01pct <= cal->soc_cs_c01pct) {
            drive_high_speed_charge(in, cal, out);
        } else {
            drive_high_speed(in, cal, out);
        }
    } else if ((in->clutch_closed == 0u) && (in->engine_allowed != 0u)) {
        drive_series(in, cal, out);
        if ((out->work_mode == (uint8_t)VCU_WM_SERIES) && (eng_turning == 0u)) {
            series_start(in, cal, out);
        }
    } else {
        drive_electric(in, cal, out);
    }
    out->eng_on = (uint8_t)((out->eng_dNm > 0) || (out->eng_on != 0u));
}
