/* The 10 ms step: input plausibility, fault reactions, then the rules. */
#include <stddef.h>

#include "vcu_core.h"
#include "vcu_fxp.h"
#include "gen/vcu_maps_gen.h"
#include "vcu_rules.h"
#include "vcu_safety.h"

#define SOC_MAX_C01PCT   10000u
#define PEDAL_MAX_PML    1000u
#define SPEED_MAX_C01KMH ((uint16_t)PHSB_CHS_SPEED_VEH_SPD_C01KMH_MAX)

int32_t vcu_init(vcu_t *v, const vcu_calib_t *cal)
{
    if (v == NULL) {
        return VCU_ERR_ARG;
    }
    *v = (vcu_t){0};
    /* Copy first, then check the copy: what was checked is exactly what runs, whatever
     * happens to the caller's struct meanwhile or later. */
    v->cal = (cal != NULL) ? *cal : vcu_calib_default;
    const int32_t rc = vcu_calib_check(&v->cal);
    if (rc != VCU_OK) {
        *v = (vcu_t){0}; /* cal_ok 0: every later call is refused */
        return rc;
    }
    v->cal_ok = 1u;
    for (uint32_t i = 0u; i < (uint32_t)PHSB_MSG_COUNT; i++) {
        v->rx[i].quiet_ms = UINT16_MAX; /* every sender silent so far: its first frame is a reference */
    }
    v->energy_mode = (uint8_t)VCU_EM_EV;
    vcu_safety_init(&v->safety);
    return VCU_OK;
}

static uint16_t speed_from_motor_c01kmh(int16_t tm_spd_rpm)
{
    return vcu_sat_u16(vcu_muldiv(vcu_abs_i32(tm_spd_rpm), 100000, VCU_MAP_RPM_PER_KMH_X1000));
}

static uint16_t abs_diff_u16(uint16_t a, uint16_t b)
{
    return (a > b) ? (uint16_t)(a - b) : (uint16_t)(b - a);
}

/* SoC supervision: out-of-range values are rejected, jumps rejected until a new value
 * is confirmed by several consistent frames (a BMS recalibration) or a charge event
 * explains them. */
static uint16_t supervise_soc(vcu_t *v, const vcu_inputs_t *in, uint8_t charged, uint32_t *faults)
{
    const vcu_calib_t *cal = &v->cal;
    if ((in->valid & VCU_SRC_BMS) == 0u) {
        return v->soc_accepted_c01pct;
    }
    if (in->soc_c01pct > SOC_MAX_C01PCT) {
        *faults |= VCU_F_SIGNAL_RANGE;
        return v->soc_accepted_c01pct;
    }
    /* A plug-in charge explains a step: the new value is taken at once. */
    if ((v->soc_have == 0u) || (charged != 0u) ||
        (abs_diff_u16(in->soc_c01pct, v->soc_accepted_c01pct) <= cal->soc_jump_max_c01pct)) {
        v->soc_accepted_c01pct = in->soc_c01pct;
        v->soc_jump_run = 0u;
    } else {
        const uint8_t consistent =
            (uint8_t)((v->soc_jump_run > 0u) && (abs_diff_u16(in->soc_c01pct, v->soc_jump_candidate_c01pct) <=
                                                 cal->soc_jump_max_c01pct));
        v->soc_jump_run = (consistent != 0u) ? (uint8_t)(v->soc_jump_run + 1u) : 1u;
        v->soc_jump_candidate_c01pct = in->soc_c01pct;
        if (v->soc_jump_run >= cal->soc_jump_confirm_frames) {
            v->soc_accepted_c01pct = in->soc_c01pct;
            v->soc_jump_run = 0u;
        } else {
            *faults |= VCU_F_SOC_JUMP;
        }
    }
    if (v->soc_have == 0u) {
        v->energy_mode = vcu_energy_initial(v->soc_accepted_c01pct, cal);
    }
    v->soc_have = 1u;
    return v->soc_accepted_c01pct;
}

/* Vehicle speed: the wheel-speed signal, or the motor's when that is lost, out of
 * range or disagrees with the motor for too long. An up/down counter debounces the
 * disagreement both ways, so one agreeing sample does not clear it. */
static uint16_t supervise_speed(vcu_t *v, const vcu_inputs_t *in, uint32_t *faults)
{
    const uint16_t from_motor = speed_from_motor_c01kmh(in->tm_spd_rpm);
    const uint8_t tm_ok = (uint8_t)((in->valid & VCU_SRC_TM) != 0u);
    uint8_t spd_ok = (uint8_t)((in->valid & VCU_SRC_SPEED) != 0u);
    if ((spd_ok != 0u) && (in->veh_spd_c01kmh > SPEED_MAX_C01KMH)) {
        *faults |= VCU_F_SIGNAL_RANGE;
        spd_ok = 0u;
    }
    if ((spd_ok != 0u) && (tm_ok != 0u)) {
        const uint8_t off = (uint8_t)(abs_diff_u16(in->veh_spd_c01kmh, from_motor) > v->cal.spd_plaus_c01kmh);
        v->spd_implaus_run = vcu_debounce(v->spd_implaus_run, off, v->cal.spd_plaus_steps);
    }
    if (v->spd_implaus_run >= vcu_debounce_cap(v->cal.spd_plaus_steps)) {
        v->spd_implaus = 1u;
    } else if (v->spd_implaus_run == 0u) {
        v->spd_implaus = 0u;
    } else {
        /* between the thresholds the verdict holds */
    }
    if (v->spd_implaus != 0u) {
        *faults |= VCU_F_SPEED_IMPLAUSIBLE;
    }
    return ((spd_ok != 0u) && (v->spd_implaus == 0u)) ? in->veh_spd_c01kmh : from_motor;
}

/* Brake pedal: clamped to 100 %; pedal frame lost -> held at its last valid value.
 * The accelerator comes from the safety layer (0 while drive is inhibited: pedal
 * lost, out of range, both pedals, waiting for a release). */
static uint16_t supervise_brake(vcu_t *v, const vcu_inputs_t *in, uint32_t *faults)
{
    if ((in->valid & VCU_SRC_PEDAL) == 0u) {
        return v->brk_held_pml;
    }
    if ((in->acc_pedal_pml > PEDAL_MAX_PML) || (in->brk_pedal_pml > PEDAL_MAX_PML)) {
        *faults |= VCU_F_SIGNAL_RANGE;
    }
    v->brk_held_pml = (uint16_t)vcu_min_i32(in->brk_pedal_pml, PEDAL_MAX_PML);
    return v->brk_held_pml;
}

/* Demand filter: drive torque rises by at most the calibrated step from where it
 * was (never from below 0); braking and any decrease act at once. */
static int32_t demand_filter(int32_t prev, int32_t target, int32_t step)
{
    if (target <= 0) {
        return target;
    }
    return vcu_min_i32(target, vcu_add_sat(vcu_max_i32(prev, 0), step));
}

/* A plug-in charge counts as a rising edge of a fresh pedal frame at standstill. */
static uint8_t charge_edge(vcu_t *v, const vcu_inputs_t *in, uint16_t v_c01kmh)
{
    if ((in->valid & VCU_SRC_PEDAL) == 0u) {
        return 0u;
    }
    const uint8_t now = (uint8_t)(in->charge_event != 0u);
    const uint8_t edge =
        (uint8_t)((now != 0u) && (v->charge_prev == 0u) && (v_c01kmh < v->cal.charge_spd_max_c01kmh));
    v->charge_prev = now;
    return edge;
}

static int32_t limit_or_zero(uint16_t valid, uint16_t src, uint16_t value)
{
    return ((valid & src) != 0u) ? (int32_t)value : 0;
}

int32_t vcu_step(vcu_t *v, const vcu_inputs_t *in, vcu_outputs_t *out)
{
    if ((v == NULL) || (in == NULL) || (out == NULL)) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    const vcu_calib_t *cal = &v->cal;
    uint32_t faults = (uint32_t)(~(uint32_t)in->valid & VCU_SRC_ALL);
    const uint16_t acc = vcu_safety_rx(&v->safety, cal, in, &faults);
    const uint16_t brk = supervise_brake(v, in, &faults);
    const uint16_t v_kmh = supervise_speed(v, in, &faults);
    const uint8_t charge = charge_edge(v, in, v_kmh);
    const uint16_t soc = supervise_soc(v, in, charge, &faults);
    const int32_t shaft_rpm = in->tm_spd_rpm;

    /* Without the drive motor or the battery the controller cannot account for power:
     * safe stop (no torque, engine off, clutch open, friction brake by pedal). */
    const uint8_t safe = (uint8_t)(((in->valid & (VCU_SRC_TM | VCU_SRC_BMS)) != (VCU_SRC_TM | VCU_SRC_BMS)) ||
                                   (v->soc_have == 0u));
    const uint8_t engine_allowed =
        (uint8_t)(((in->valid & (VCU_SRC_ENG | VCU_SRC_ISG)) == (VCU_SRC_ENG | VCU_SRC_ISG)) &&
                  (v->spd_implaus == 0u) && (safe == 0u));

    const int32_t td =
        demand_filter(v->td_prev_dNm, vcu_demand_dNm(acc, brk, shaft_rpm, cal), cal->td_slew_dNm_per_step);
    v->td_prev_dNm = td;

    vcu_split_t split = {0};
    if (safe != 0u) {
        faults |= VCU_F_SAFE_STOP;
        v->clutch_closed = 0u;
        split.brk_fric_shaft_dNm = vcu_max_i32(vcu_neg_sat(td), 0);
        split.work_mode = (uint8_t)VCU_WM_SAFE;
    } else {
        v->energy_mode = vcu_energy_next(v->energy_mode, soc, charge, cal);
        v->clutch_closed = vcu_clutch_next(
            v->clutch_closed, (uint8_t)((engine_allowed != 0u) && (v->energy_mode != (uint8_t)VCU_EM_EV)),
            v_kmh, shaft_rpm, (uint8_t)(td < 0), cal);
        /* The auxiliary load draws on the battery too: it lowers what the machines may
         * draw and raises what they may charge. Limits lost: nothing either way. */
        const uint8_t lim_ok = (uint8_t)((in->valid & VCU_SRC_BMS_LIM) != 0u);
        const int32_t aux_W = (int32_t)cal->aux_pwr_hW * 100;
        const vcu_split_in_t s = {
            .energy_mode = v->energy_mode,
            .clutch_closed = v->clutch_closed,
            .engine_allowed = engine_allowed,
            .soc_c01pct = soc,
            .td_dNm = td,
            .shaft_rpm = shaft_rpm,
            .eng_rpm = in->eng_spd_rpm,
            .v_c01kmh = v_kmh,
            .brk_pml = brk,
            .tm_mot_max_dNm = limit_or_zero(in->valid, VCU_SRC_TM_LIM, in->tm_trq_mot_max_dNm),
            .tm_gen_max_dNm = limit_or_zero(in->valid, VCU_SRC_TM_LIM, in->tm_trq_gen_max_dNm),
            .isg_mot_max_dNm = limit_or_zero(in->valid, VCU_SRC_ISG_LIM, in->isg_trq_mot_max_dNm),
            .isg_gen_max_dNm = limit_or_zero(in->valid, VCU_SRC_ISG_LIM, in->isg_trq_gen_max_dNm),
            .p_dis_max_W = (lim_ok != 0u) ? vcu_max_i32((int32_t)in->p_dis_max_hW * 100 - aux_W, 0) : 0,
            .p_chg_max_W = (lim_ok != 0u) ? ((int32_t)in->p_chg_max_hW * 100 + aux_W) : 0,
            .regen_act_dNm = vcu_regen_delivered_dNm(in, v->clutch_closed),
        };
        vcu_split(&s, cal, &split);
    }

    *out = (vcu_outputs_t){0};
    out->tm_trq_dNm = vcu_sat_i16(split.tm_dNm);
    out->isg_trq_dNm = vcu_sat_i16(split.isg_dNm);
    out->eng_trq_dNm = vcu_sat_i16(split.eng_dNm);
    out->eng_spd_req_rpm = vcu_sat_u16(split.apu_spd_rpm);
    out->brk_fric_daNm = vcu_sat_u16(vcu_muldiv(split.brk_fric_shaft_dNm, VCU_MAP_FINAL_DRIVE_X100, 10000));
    out->eng_on = split.eng_on;
    out->clutch_closed = v->clutch_closed;
    out->energy_mode = v->energy_mode;
    out->work_mode = split.work_mode;
    out->series_sub = split.series_sub;
    out->fault_flags = faults;
    out->soc_used_c01pct = soc;
    out->td_dNm = td;
    /* Every command passes the safety layer; the strategy's clutch follows it. */
    vcu_safety_tx(&v->safety, cal, in, out);
    v->clutch_closed = out->clutch_closed;
    v->last_out = *out;
    return VCU_OK;
}

int32_t vcu_safety_hits(const vcu_t *v, uint32_t *hits, uint32_t n)
{
    if ((v == NULL) || (hits == NULL)) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    uint32_t i = 0u;
    while ((i < n) && (i < VCU_SAFETY_RULES)) {
        hits[i] = v->safety.hits[i];
        i++;
    }
    return (int32_t)i; /* at most VCU_SAFETY_RULES */
}

uint32_t vcu_sizeof_ctx(void)
{
    return (uint32_t)sizeof(vcu_t);
}
uint32_t vcu_sizeof_inputs(void)
{
    return (uint32_t)sizeof(vcu_inputs_t);
}
uint32_t vcu_sizeof_outputs(void)
{
    return (uint32_t)sizeof(vcu_outputs_t);
}
uint32_t vcu_sizeof_calib(void)
{
    return (uint32_t)sizeof(vcu_calib_t);
}
const vcu_calib_t *vcu_calib_defaults(void)
{
    return &vcu_calib_default;
}
