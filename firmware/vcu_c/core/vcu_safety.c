/* The safety layer (vcu_safety.h, docs/safety.md). Sign convention as everywhere in
 * the core: torques at each machine's shaft, motoring positive; shaft speed signed,
 * forward positive. */
#include "vcu_safety.h"

#include "vcu_fxp.h"
#include "gen/vcu_maps_gen.h"

#define PEDAL_MAX_PML 1000u
#define HIST_LEN      3u

void vcu_safety_init(vcu_safety_t *s)
{
    *s = (vcu_safety_t){0};
    /* A reset can happen mid-drive with the pedal down: wait for a release. */
    s->release_wait = 1u;
}

/*@ assigns \nothing; */
uint32_t vcu_sizeof_safety(void)
{
    return (uint32_t)sizeof(vcu_safety_t);
}

/*@ assigns \nothing;
    ensures \result == vcu_has(in, src); */
static uint8_t has(const vcu_inputs_t *in, uint16_t src)
{
    return (uint8_t)((in->valid & src) != 0u);
}

/* Torque-cutting conditions that the layer sees itself in the inputs: the drive
 * motor, the battery, their limits or the pedals lost, an accelerator or torque
 * monitoring fault. */
/*@ assigns \nothing;
    ensures \result != 0 <==>
      ((in->valid & (VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM | VCU_SRC_PEDAL)) !=
         (VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM | VCU_SRC_PEDAL) ||
       s->acc_fault != 0 || s->trq_fault != 0); */
static uint8_t torque_cut_inputs(const vcu_safety_t *s, const vcu_inputs_t *in)
{
    const uint16_t needed = VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM | VCU_SRC_PEDAL;
    return (uint8_t)(((in->valid & needed) != needed) || (s->acc_fault != 0u) || (s->trq_fault != 0u));
}

uint16_t vcu_safety_rx(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, uint32_t *faults)
{
    const uint8_t pedal_ok = has(in, VCU_SRC_PEDAL);
    uint8_t released = 0u;
    uint16_t acc = 0u;
    if (pedal_ok != 0u) {
        acc = in->acc_pedal_pml;
        const uint16_t brk = (uint16_t)vcu_min_i32(in->brk_pedal_pml, PEDAL_MAX_PML);
        released = (uint8_t)(acc <= cal->pedal_deadband_pml);
        if (acc > PEDAL_MAX_PML) {
            s->acc_fault = 1u; /* counts as 0 until it is back in range and released */
        } else if (released != 0u) {
            s->acc_fault = 0u;
        } else {
            /* in range but pressed: a latched fault stays */
        }
        if ((acc > cal->pedal_both_pml) && (brk > cal->pedal_both_pml)) {
            s->brake_override = 1u;
        } else if (released != 0u) {
            s->brake_override = 0u;
        } else {
            /* override holds until the accelerator is released */
        }
        s->brk_held_pml = brk;
    }
    if (torque_cut_inputs(s, in) != 0u) {
        s->release_wait = 1u;
    } else if (released != 0u) {
        s->release_wait = 0u;
    } else {
        /* waiting for the driver */
    }
    if (s->acc_fault != 0u) {
        *faults |= VCU_F_ACC_RANGE;
    }
    if (s->brake_override != 0u) {
        *faults |= VCU_F_PEDAL_BOTH;
    }
    const uint8_t drive_ok = (uint8_t)((pedal_ok != 0u) && (s->release_wait == 0u) && (s->acc_fault == 0u) &&
                                       (s->brake_override == 0u));
    return (drive_ok != 0u) ? acc : 0u;
}

/* Electric power of a machine for a shaft torque and speed (> 0 drawn), with the
 * calibration's efficiency, as the BMS limits are checked. */
/*@ assigns \nothing; */
static int32_t elec_W(int32_t trq_dNm, int32_t spd_rpm, const vcu_calib_t *cal)
{
    const int32_t mech_W = vcu_power_W(trq_dNm, spd_rpm);
    return (mech_W > 0) ? vcu_muldiv(mech_W, 100, cal->eta_elec_pct)
                        : vcu_muldiv(mech_W, cal->eta_elec_pct, 100);
}

/* Largest torque magnitude whose electric power magnitude is at most p_W. */
/*@ assigns \nothing; */
static int32_t trq_for_elec_dNm(int32_t p_W, int32_t spd_rpm, uint8_t generating, const vcu_calib_t *cal)
{
    const int32_t p = vcu_max_i32(p_W, 0);
    const int32_t mech_W =
        (generating != 0u) ? vcu_muldiv(p, 100, cal->eta_elec_pct) : vcu_muldiv(p, cal->eta_elec_pct, 100);
    return vcu_trq_from_power_dNm(mech_W, vcu_abs_i32(spd_rpm));
}

/*@ assigns \nothing; */
static int16_t hist_min(const int16_t h[HIST_LEN])
{
    return (int16_t)vcu_min_i32(h[0], vcu_min_i32(h[1], h[2]));
}

/*@ assigns \nothing; */
static int16_t hist_max(const int16_t h[HIST_LEN])
{
    return (int16_t)vcu_max_i32(h[0], vcu_max_i32(h[1], h[2]));
}

/* One machine's torque monitoring: the actual must lie within the span of the last
 * commands (the transport delay is one to two steps) plus a tolerance, debounced
 * (vcu_debounce: a deviation present in more than a quarter of the samples counts). Returns 1 when the
 * machine deviates persistently. */
/*@ assigns *run; */
static uint8_t trq_monitor(uint8_t *run, const int16_t hist[HIST_LEN], int16_t act_dNm, uint8_t fresh,
                           const vcu_calib_t *cal)
{
    if (fresh != 0u) {
        const int32_t lo = hist_min(hist);
        const int32_t hi = hist_max(hist);
        const int32_t tol =
            (int32_t)cal->trq_mon_tol_dNm +
            vcu_muldiv(vcu_max_i32(vcu_abs_i32(lo), vcu_abs_i32(hi)), cal->trq_mon_tol_pct, 100);
        const uint8_t off = (uint8_t)((act_dNm < (lo - tol)) || (act_dNm > (hi + tol)));
        *run = vcu_debounce(*run, off, cal->trq_mon_steps);
    }
    return (uint8_t)(*run >= vcu_debounce_cap(cal->trq_mon_steps));
}

/* A latched fault clears only on a release of the accelerator that follows a press seen
 * while the fault was latched: a driver action after the fault, not the level of a pedal
 * that happens to be up (while braking it is up anyway). */
/*@ assigns *pressed; */
static void note_press(uint8_t fault, uint8_t *pressed, uint8_t pedal_ok, uint8_t released)
{
    if (fault == 0u) {
        *pressed = 0u;
    } else if ((pedal_ok != 0u) && (released == 0u)) {
        *pressed = 1u;
    } else {
        /* waiting for the press */
    }
}

/*@ requires \separated(s, cal, in);
    assigns s->trq_mon_run[0 .. 2], s->trq_fault; */
static void monitor_torques(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, uint8_t released)
{
    const uint8_t tm =
        trq_monitor(&s->trq_mon_run[0], s->tm_hist_dNm, in->tm_trq_act_dNm, has(in, VCU_SRC_TM), cal);
    const uint8_t isg =
        trq_monitor(&s->trq_mon_run[1], s->isg_hist_dNm, in->isg_trq_act_dNm, has(in, VCU_SRC_ISG), cal);
    const uint8_t eng =
        trq_monitor(&s->trq_mon_run[2], s->eng_hist_dNm, in->eng_trq_act_dNm, has(in, VCU_SRC_ENG), cal);
    const uint8_t quiet =
        (uint8_t)((s->trq_mon_run[0] == 0u) && (s->trq_mon_run[1] == 0u) && (s->trq_mon_run[2] == 0u));
    if ((tm | isg | eng) != 0u) {
        s->trq_fault = 1u;
    } else if ((quiet != 0u) && (released != 0u) && (s->trq_fault_pressed != 0u)) {
        s->trq_fault = 0u; /* cleared only once the actuals agree and the driver released */
    } else {
        /* latched */
    }
}

/* Engine ECU speed against the shaft while the clutch has been closed a few steps
 * (the ECU's frame lags the clutch by a step or two). */
/*@ requires \separated(s, cal, in);
    assigns s->eng_spd_run, s->eng_spd_fault; */
static void monitor_engine_speed(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in,
                                 uint8_t released)
{
    if ((s->clutch_prev != 0u) && (s->clutch_steps >= HIST_LEN) && (has(in, VCU_SRC_ENG) != 0u)) {
        const int32_t diff = vcu_abs_i32((int32_t)in->eng_spd_rpm - in->tm_spd_rpm);
        s->eng_spd_run = vcu_debounce(s->eng_spd_run, (uint8_t)(diff > (int32_t)cal->eng_spd_plaus_rpm),
                                      cal->eng_spd_plaus_steps);
        if (s->eng_spd_run >= vcu_debounce_cap(cal->eng_spd_plaus_steps)) {
            s->eng_spd_fault = 1u;
        }
    } else if ((s->eng_spd_fault != 0u) && (released != 0u) && (s->eng_spd_fault_pressed != 0u)) {
        /* Clutch open, so nothing to compare: the driver's release after a press re-arms
         * it; a persisting fault is found again once the clutch has closed. */
        s->eng_spd_fault = 0u;
        s->eng_spd_run = 0u;
    } else {
        /* nothing to compare */
    }
}

/*@ assigns cmd->tm_trq_dNm, cmd->isg_trq_dNm, cmd->eng_trq_dNm, cmd->eng_spd_req_rpm, cmd->eng_on,
            cmd->clutch_closed, cmd->work_mode, cmd->series_sub;
    ensures cmd->tm_trq_dNm == 0 && cmd->isg_trq_dNm == 0 && cmd->eng_trq_dNm == 0 && cmd->clutch_closed == 0;
    ensures cmd->eng_on == 0; */
static void safe_stop(vcu_outputs_t *cmd)
{
    cmd->tm_trq_dNm = 0;
    cmd->isg_trq_dNm = 0;
    cmd->eng_trq_dNm = 0;
    cmd->eng_spd_req_rpm = 0u;
    cmd->eng_on = 0u;
    cmd->clutch_closed = 0u;
    cmd->work_mode = (uint8_t)VCU_WM_SAFE;
    cmd->series_sub = (uint8_t)VCU_SS_NONE;
}

/* No positive torque towards the wheels: the drive motor at most 0, and with the
 * clutch closed the engine off and the ISG at most 0. */
/*@ assigns cmd->tm_trq_dNm, cmd->eng_trq_dNm, cmd->isg_trq_dNm;
    ensures vcu_no_drive(cmd); */
static void no_drive_torque(vcu_outputs_t *cmd)
{
    cmd->tm_trq_dNm = (int16_t)vcu_min_i32(cmd->tm_trq_dNm, 0);
    if (cmd->clutch_closed != 0u) {
        cmd->eng_trq_dNm = 0;
        cmd->isg_trq_dNm = (int16_t)vcu_min_i32(cmd->isg_trq_dNm, 0);
    }
}

/*@ assigns \nothing;
    ensures \result == vcu_wheel_dNm(cmd); */
static int32_t wheel_drive_dNm(const vcu_outputs_t *cmd)
{
    return (int32_t)cmd->tm_trq_dNm +
           ((cmd->clutch_closed != 0u) ? ((int32_t)cmd->eng_trq_dNm + cmd->isg_trq_dNm) : 0);
}

/* APU shaft on its own (clutch open): the ISG absorbs what the engine gives, no more,
 * and the engine gives no more than the ISG absorbs. Applied after every rule that
 * may cut one of the two. */
/*@ assigns cmd->eng_trq_dNm, cmd->isg_trq_dNm; */
static void apu_balance(vcu_outputs_t *cmd)
{
    if (cmd->clutch_closed == 0u) {
        const int32_t absorbed_dNm = vcu_max_i32(-(int32_t)cmd->isg_trq_dNm, 0);
        const int32_t eng_dNm = vcu_clamp_i32(cmd->eng_trq_dNm, 0, absorbed_dNm);
        cmd->eng_trq_dNm = vcu_sat_i16(eng_dNm);
        if (cmd->isg_trq_dNm < 0) {
            cmd->isg_trq_dNm = vcu_sat_i16(-eng_dNm);
        }
    }
}

/* Engine speed above which it gets no fuel: its maximum plus the cross-check's band, so
 * an APU's overshoot of its set-point does not cut it. */
/*@ assigns \nothing;
    ensures \result == cal->eng_spd_max_rpm + cal->eng_spd_plaus_rpm; */
static int32_t eng_spd_over_rpm(const vcu_calib_t *cal)
{
    return (int32_t)cal->eng_spd_max_rpm + (int32_t)cal->eng_spd_plaus_rpm;
}

/* R4: clutch and engine only where the engine can run, on a healthy engine side. */
/* it opens the clutch and stops the engine, never the reverse */
/*@ requires \separated(s, cal, in, cmd);
    assigns cmd->eng_trq_dNm, cmd->isg_trq_dNm, cmd->eng_on, cmd->eng_spd_req_rpm, cmd->clutch_closed;
    ensures \old(cmd->clutch_closed) == 0 ==> cmd->clutch_closed == 0;
    ensures \old(cmd->eng_on) == 0 ==> cmd->eng_on == 0;
    ensures !(vcu_src(in, VCU_SRC_ENG) && vcu_src(in, VCU_SRC_ISG) && s->eng_spd_fault == 0) ==>
              (cmd->eng_on == 0 && cmd->clutch_closed == 0); */
static void rule_engine_speed(const vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in,
                              vcu_outputs_t *cmd)
{
    const int32_t shaft = in->tm_spd_rpm;
    const uint8_t side_ok =
        (uint8_t)((has(in, VCU_SRC_ENG) != 0u) && (has(in, VCU_SRC_ISG) != 0u) && (s->eng_spd_fault == 0u));
    if (side_ok == 0u) {
        cmd->eng_trq_dNm = 0;
        cmd->isg_trq_dNm = 0;
        cmd->eng_on = 0u;
        cmd->eng_spd_req_rpm = 0u;
        cmd->clutch_closed = 0u;
        return;
    }
    if (cmd->clutch_closed != 0u) {
        const int32_t need = (s->clutch_prev != 0u) ? cal->clutch_hold_min_rpm : cal->eng_spd_min_rpm;
        if ((shaft < need) || (shaft > cal->eng_spd_max_rpm)) {
            cmd->clutch_closed = 0u; /* the engine would stall or overspeed */
        }
    }
    const uint8_t fuel_ok =
        (uint8_t)((in->eng_spd_rpm >= cal->eng_spd_min_rpm) && (in->eng_spd_rpm <= eng_spd_over_rpm(cal)) &&
                  ((cmd->clutch_closed == 0u) || (shaft >= cal->eng_spd_min_rpm)));
    if (fuel_ok == 0u) {
        cmd->eng_trq_dNm = 0; /* eng_on may stay: the ISG spins the engine up first */
    }
    apu_balance(cmd);
    if (cmd->eng_on == 0u) {
        cmd->eng_trq_dNm = 0;
        cmd->eng_spd_req_rpm = 0u;
    }
}

/* R6: each machine within what it reports it can do now (nothing when unknown). */
/*@ requires \separated(cal, in, cmd);
    assigns cmd->tm_trq_dNm, cmd->isg_trq_dNm, cmd->eng_trq_dNm; */
static void rule_limits(const vcu_calib_t *cal, const vcu_inputs_t *in, vcu_outputs_t *cmd)
{
    (void)cal;
    const int32_t curve = vcu_lut(&vcu_map_tm_max, vcu_abs_i32(in->tm_spd_rpm));
    const uint8_t tm_lim = has(in, VCU_SRC_TM_LIM);
    const int32_t tm_mot = (tm_lim != 0u) ? vcu_min_i32(in->tm_trq_mot_max_dNm, curve) : 0;
    const int32_t tm_gen = (tm_lim != 0u) ? vcu_min_i32(in->tm_trq_gen_max_dNm, curve) : 0;
    cmd->tm_trq_dNm = (int16_t)vcu_clamp_i32(cmd->tm_trq_dNm, -tm_gen, tm_mot);
    const uint8_t isg_lim = has(in, VCU_SRC_ISG_LIM);
    const int32_t isg_mot = (isg_lim != 0u) ? (int32_t)in->isg_trq_mot_max_dNm : 0;
    const int32_t isg_gen = (isg_lim != 0u) ? (int32_t)in->isg_trq_gen_max_dNm : 0;
    cmd->isg_trq_dNm = (int16_t)vcu_clamp_i32(cmd->isg_trq_dNm, -isg_gen, isg_mot);
    const int32_t n_eng = (cmd->clutch_closed != 0u) ? (int32_t)in->tm_spd_rpm : (int32_t)in->eng_spd_rpm;
    cmd->eng_trq_dNm = (int16_t)vcu_clamp_i32(cmd->eng_trq_dNm, 0, vcu_lut(&vcu_map_eng_full, n_eng));
}

/* The torque with its sign, its magnitude at most mag_dNm (>= 0). */
/*@ assigns \nothing; */
static int16_t trim_dNm(int16_t trq_dNm, int32_t mag_dNm)
{
    const int32_t mag = vcu_min_i32(vcu_abs_i32(trq_dNm), vcu_max_i32(mag_dNm, 0));
    return (int16_t)((trq_dNm < 0) ? -mag : mag);
}

/* R7's margin for a pair of electric powers: the estimate is as good as the maps behind
 * the strategy's APU table, so an absolute part plus a share of the power moved keeps
 * the rule out of normal driving. It is taken from the torques being judged (after any
 * trim), so a trimmed command is held to the margin of what it now moves. */
/*@ assigns \nothing; */
static int32_t battery_tol_W(const vcu_calib_t *cal, int32_t p_tm_W, int32_t p_isg_W)
{
    const int32_t moved_W = vcu_add_sat(vcu_abs_i32(p_tm_W), vcu_abs_i32(p_isg_W));
    return vcu_add_sat((int32_t)cal->bms_pwr_tol_hW * 100, vcu_muldiv(moved_W, cal->bms_pwr_tol_pct, 100));
}

/*@ assigns \nothing; */
static uint8_t over_discharge(const vcu_calib_t *cal, int32_t p_tm_W, int32_t p_isg_W, int32_t dis_W)
{
    return (uint8_t)(vcu_add_sat(p_tm_W, p_isg_W) > vcu_add_sat(dis_W, battery_tol_W(cal, p_tm_W, p_isg_W)));
}

/*@ assigns \nothing; */
static uint8_t over_charge(const vcu_calib_t *cal, int32_t p_tm_W, int32_t p_isg_W, int32_t chg_W)
{
    return (uint8_t)(vcu_add_sat(p_tm_W, p_isg_W) < -vcu_add_sat(chg_W, battery_tol_W(cal, p_tm_W, p_isg_W)));
}

/* The speed the ISG turns at, as R7 must assume it: the shaft's with the clutch closed;
 * with it open the APU shaft's, measured by the ECU, but while that and the strategy's
 * set-point disagree (spin-up, a wrong set-point) whichever is worse for the check:
 * a motoring ISG draws most at the higher speed and a generating one charges most at
 * it, and each offsets the other side least at the lower. */
/*@ assigns \nothing; */
static int32_t isg_spd_rpm(const vcu_inputs_t *in, const vcu_outputs_t *cmd, uint8_t high)
{
    if (cmd->clutch_closed != 0u) {
        return in->tm_spd_rpm;
    }
    const int32_t measured_rpm = in->eng_spd_rpm;
    const int32_t setpoint_rpm = cmd->eng_spd_req_rpm;
    return (high != 0u) ? vcu_max_i32(measured_rpm, setpoint_rpm) : vcu_min_i32(measured_rpm, setpoint_rpm);
}

/* The ISG's electric power at its worst-case speed for a discharge (for_charge 0) or a
 * charge check (1). */
/*@ assigns \nothing; */
static int32_t isg_elec_W(const vcu_calib_t *cal, const vcu_inputs_t *in, const vcu_outputs_t *cmd,
                          uint8_t for_charge)
{
    const uint8_t motoring = (uint8_t)(cmd->isg_trq_dNm > 0);
    const uint8_t high = (for_charge != 0u) ? (uint8_t)(motoring == 0u) : motoring;
    return elec_W(cmd->isg_trq_dNm, isg_spd_rpm(in, cmd, high), cal);
}

/* R7: the machines' electric power within the BMS limits (both 0 when the limits
 * frame is lost); drive motor first, then the ISG with the engine it balances. */
/*@ requires \separated(cal, in, cmd);
    assigns cmd->tm_trq_dNm, cmd->isg_trq_dNm, cmd->eng_trq_dNm; */
static void rule_battery(const vcu_calib_t *cal, const vcu_inputs_t *in, vcu_outputs_t *cmd)
{
    const uint8_t lim_ok = has(in, VCU_SRC_BMS_LIM);
    const int32_t aux_W = (int32_t)cal->aux_pwr_hW * 100;
    const int32_t dis_W = (lim_ok != 0u) ? vcu_max_i32((int32_t)in->p_dis_max_hW * 100 - aux_W, 0) : 0;
    const int32_t chg_W = (lim_ok != 0u) ? ((int32_t)in->p_chg_max_hW * 100 + aux_W) : 0;
    const int32_t n_tm = in->tm_spd_rpm;
    const int32_t p_isg_dis = isg_elec_W(cal, in, cmd, 0u);
    const int32_t p_tm = elec_W(cmd->tm_trq_dNm, n_tm, cal);
    if (over_discharge(cal, p_tm, p_isg_dis, dis_W) != 0u) {
        if (p_tm > 0) {
            const int32_t room_W = vcu_sub_sat(dis_W, p_isg_dis);
            cmd->tm_trq_dNm = trim_dNm(cmd->tm_trq_dNm, trq_for_elec_dNm(room_W, n_tm, 0u, cal));
        }
        if ((over_discharge(cal, elec_W(cmd->tm_trq_dNm, n_tm, cal), p_isg_dis, dis_W) != 0u) &&
            (cmd->isg_trq_dNm > 0)) {
            cmd->isg_trq_dNm = 0;
        }
    }
    /* The charge side judges what the discharge side left (a motoring ISG just cut
     * offsets no regeneration any more). */
    const int32_t p_isg_chg = isg_elec_W(cal, in, cmd, 1u);
    const int32_t p_tm2 = elec_W(cmd->tm_trq_dNm, n_tm, cal);
    if (over_charge(cal, p_tm2, p_isg_chg, chg_W) != 0u) {
        if (p_tm2 < 0) {
            /* Less regeneration (also a motor pushing forward while the bus rolls back:
             * that generates too); rule R2 hands lost braking to the friction brake. */
            const int32_t room_W = vcu_add_sat(chg_W, p_isg_chg); /* p_isg < 0 when generating */
            cmd->tm_trq_dNm = trim_dNm(cmd->tm_trq_dNm, trq_for_elec_dNm(room_W, n_tm, 1u, cal));
        }
        const int32_t p_tm3 = elec_W(cmd->tm_trq_dNm, n_tm, cal);
        if ((over_charge(cal, p_tm3, p_isg_chg, chg_W) != 0u) && (cmd->isg_trq_dNm < 0)) {
            const int32_t room_W = vcu_add_sat(chg_W, p_tm3);
            const int32_t gen_dNm = trq_for_elec_dNm(room_W, isg_spd_rpm(in, cmd, 1u), 1u, cal);
            const int32_t cut_dNm =
                -(int32_t)cmd->isg_trq_dNm - vcu_min_i32(gen_dNm, -(int32_t)cmd->isg_trq_dNm);
            cmd->isg_trq_dNm = vcu_sat_i16((int32_t)cmd->isg_trq_dNm + cut_dNm);
            /* the engine gives way too */
            cmd->eng_trq_dNm = vcu_sat_i16(vcu_max_i32((int32_t)cmd->eng_trq_dNm - cut_dNm, 0));
        }
    }
}

/* R8: drive torque rises at most by the calibrated step; braking is never limited. */
/*@ requires \separated(s, cal, cmd);
    assigns cmd->tm_trq_dNm, cmd->isg_trq_dNm, cmd->eng_trq_dNm; */
static void rule_rate(const vcu_safety_t *s, const vcu_calib_t *cal, vcu_outputs_t *cmd)
{
    const int32_t drive = wheel_drive_dNm(cmd);
    const int32_t max_drive = s->drive_prev_dNm + cal->drive_rate_max_dNm_per_step;
    if (drive > max_drive) {
        int32_t excess = drive - max_drive;
        const int32_t from_tm = vcu_min_i32(excess, vcu_max_i32(cmd->tm_trq_dNm, 0));
        cmd->tm_trq_dNm = (int16_t)(cmd->tm_trq_dNm - from_tm);
        excess -= from_tm;
        if ((excess > 0) && (cmd->clutch_closed != 0u)) {
            const int32_t from_eng = vcu_min_i32(excess, cmd->eng_trq_dNm);
            cmd->eng_trq_dNm = (int16_t)(cmd->eng_trq_dNm - from_eng);
            excess -= from_eng;
            cmd->isg_trq_dNm =
                (int16_t)(cmd->isg_trq_dNm - vcu_min_i32(excess, vcu_max_i32(cmd->isg_trq_dNm, 0)));
        }
    }
}

/* After R7: the excess over R8's step comes off the engine (clutched), never off the
 * drive motor, whose torque R7 has just set against the battery. */
/*@ requires \separated(s, cal, cmd);
    assigns cmd->eng_trq_dNm; */
static void rule_rate_engine(const vcu_safety_t *s, const vcu_calib_t *cal, vcu_outputs_t *cmd)
{
    const int32_t excess_dNm = wheel_drive_dNm(cmd) - (s->drive_prev_dNm + cal->drive_rate_max_dNm_per_step);
    if ((excess_dNm > 0) && (cmd->clutch_closed != 0u)) {
        cmd->eng_trq_dNm = vcu_sat_i16(vcu_max_i32((int32_t)cmd->eng_trq_dNm - excess_dNm, 0));
    }
}

/* No torque towards the wheels (R1, R5) as a predicate. */
/*@ assigns \nothing;
    ensures \result == 0 <==> vcu_no_drive(cmd); */
static uint8_t drives(const vcu_outputs_t *cmd)
{
    return (uint8_t)((cmd->tm_trq_dNm > 0) ||
                     ((cmd->clutch_closed != 0u) && ((cmd->eng_trq_dNm != 0) || (cmd->isg_trq_dNm > 0))));
}

/*@ assigns \nothing;
    ensures \result != 0 <==> (lo <= x && x <= hi); */
static uint8_t within(int32_t x, int32_t lo, int32_t hi)
{
    return (uint8_t)((x >= lo) && (x <= hi));
}

/* R4 and R6 on the final command. */
/*@ assigns \nothing;
    ensures \result != 0 ==> vcu_engine_side(cal, in, cmd, s->clutch_prev, s->eng_spd_fault); */
static uint8_t engine_side_holds(const vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in,
                                 const vcu_outputs_t *cmd)
{
    const int32_t shaft_rpm = in->tm_spd_rpm;
    const uint8_t side_ok =
        (uint8_t)((has(in, VCU_SRC_ENG) != 0u) && (has(in, VCU_SRC_ISG) != 0u) && (s->eng_spd_fault == 0u));
    if (side_ok == 0u) {
        return (uint8_t)((cmd->eng_trq_dNm == 0) && (cmd->isg_trq_dNm == 0) && (cmd->clutch_closed == 0u));
    }
    uint8_t ok = 1u;
    if (cmd->clutch_closed != 0u) {
        const int32_t need_rpm = (s->clutch_prev != 0u) ? cal->clutch_hold_min_rpm : cal->eng_spd_min_rpm;
        ok = (uint8_t)(ok & within(shaft_rpm, need_rpm, cal->eng_spd_max_rpm));
    } else {
        ok = (uint8_t)(ok & within(cmd->eng_trq_dNm, 0, vcu_max_i32(-(int32_t)cmd->isg_trq_dNm, 0)));
    }
    if (cmd->eng_trq_dNm > 0) {
        ok = (uint8_t)(ok & (uint8_t)((cmd->eng_on != 0u) &&
                                      within(in->eng_spd_rpm, cal->eng_spd_min_rpm, eng_spd_over_rpm(cal)) &&
                                      ((cmd->clutch_closed == 0u) || (shaft_rpm >= cal->eng_spd_min_rpm))));
    }
    return ok;
}

/*@ assigns \nothing;
    ensures \result != 0 ==> vcu_within_limits(in, cmd); */
static uint8_t limits_hold(const vcu_inputs_t *in, const vcu_outputs_t *cmd)
{
    const int32_t curve_dNm = vcu_lut(&vcu_map_tm_max, vcu_abs_i32(in->tm_spd_rpm));
    const uint8_t tl = has(in, VCU_SRC_TM_LIM);
    const uint8_t il = has(in, VCU_SRC_ISG_LIM);
    const int32_t tm_mot = (tl != 0u) ? vcu_min_i32(in->tm_trq_mot_max_dNm, curve_dNm) : 0;
    const int32_t tm_gen = (tl != 0u) ? vcu_min_i32(in->tm_trq_gen_max_dNm, curve_dNm) : 0;
    const int32_t isg_mot = (il != 0u) ? (int32_t)in->isg_trq_mot_max_dNm : 0;
    const int32_t isg_gen = (il != 0u) ? (int32_t)in->isg_trq_gen_max_dNm : 0;
    const int32_t n_eng = (cmd->clutch_closed != 0u) ? (int32_t)in->tm_spd_rpm : (int32_t)in->eng_spd_rpm;
    return (uint8_t)(within(cmd->tm_trq_dNm, -tm_gen, tm_mot) &&
                     within(cmd->isg_trq_dNm, -isg_gen, isg_mot) &&
                     within(cmd->eng_trq_dNm, 0, vcu_lut(&vcu_map_eng_full, n_eng)));
}

/*@ assigns \nothing; */
static uint8_t battery_holds(const vcu_calib_t *cal, const vcu_inputs_t *in, const vcu_outputs_t *cmd)
{
    const uint8_t lim_ok = has(in, VCU_SRC_BMS_LIM);
    const int32_t aux_W = (int32_t)cal->aux_pwr_hW * 100;
    const int32_t dis_W = (lim_ok != 0u) ? vcu_max_i32((int32_t)in->p_dis_max_hW * 100 - aux_W, 0) : 0;
    const int32_t chg_W = (lim_ok != 0u) ? ((int32_t)in->p_chg_max_hW * 100 + aux_W) : 0;
    const int32_t p_tm = elec_W(cmd->tm_trq_dNm, in->tm_spd_rpm, cal);
    return (uint8_t)((over_discharge(cal, p_tm, isg_elec_W(cal, in, cmd, 0u), dis_W) == 0u) &&
                     (over_charge(cal, p_tm, isg_elec_W(cal, in, cmd, 1u), chg_W) == 0u));
}

/* Every rule as a predicate on the final command: the repairs above must leave a
 * command for which this holds; the fuzzers and tests check the same from outside. */
uint8_t vcu_safety_rules_hold(const vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in,
                              const vcu_outputs_t *cmd)
{
    const uint8_t drive_ok =
        (uint8_t)((has(in, VCU_SRC_PEDAL) != 0u) && (s->release_wait == 0u) && (s->acc_fault == 0u) &&
                  (s->brake_override == 0u) && (s->brk_held_pml <= cal->pedal_deadband_pml));
    const uint8_t no_drive_ok = (uint8_t)((drive_ok != 0u) || (drives(cmd) == 0u));
    const uint8_t direction_ok =
        (uint8_t)((cmd->tm_trq_dNm >= 0) || (in->tm_spd_rpm > cal->regen_spd_min_rpm));
    const uint8_t rate_ok =
        (uint8_t)(wheel_drive_dNm(cmd) <= (s->drive_prev_dNm + cal->drive_rate_max_dNm_per_step));
    return (uint8_t)(no_drive_ok && direction_ok && engine_side_holds(s, cal, in, cmd) &&
                     limits_hold(in, cmd) && battery_holds(cal, in, cmd) && rate_ok);
}

int32_t vcu_regen_delivered_dNm(const vcu_inputs_t *in, uint8_t clutch_closed)
{
    int32_t wheel_dNm = has(in, VCU_SRC_TM) ? (int32_t)in->tm_trq_act_dNm : 0;
    if (clutch_closed != 0u) {
        wheel_dNm += has(in, VCU_SRC_ISG) ? (int32_t)in->isg_trq_act_dNm : 0;
        wheel_dNm += has(in, VCU_SRC_ENG) ? (int32_t)in->eng_trq_act_dNm : 0;
    }
    return vcu_max_i32(-wheel_dNm, 0);
}

/* R2: the friction brake gives what the pedal asks minus the regenerative torque that
 * is both commanded and delivered, in the same step: a motor that does not follow (or
 * lags its command) leaves its share to the friction brake at once. */
/*@ requires \valid_read(in) && \separated(cal, in, cmd);
    assigns cmd->brk_fric_daNm; */
static void rule_friction(const vcu_calib_t *cal, const vcu_inputs_t *in, uint16_t brk_pml,
                          vcu_outputs_t *cmd)
{
    if (brk_pml <= cal->pedal_deadband_pml) {
        return;
    }
    const int32_t demand_dNm = ((int32_t)brk_pml * cal->brk_trq_max_Nm) / 100;
    const int32_t regen_dNm =
        vcu_min_i32(vcu_max_i32(-wheel_drive_dNm(cmd), 0), vcu_regen_delivered_dNm(in, cmd->clutch_closed));
    const int32_t fric_dNm = vcu_max_i32(demand_dNm - regen_dNm, 0);
    const uint16_t fric_daNm = vcu_sat_u16(vcu_muldiv(fric_dNm, VCU_MAP_FINAL_DRIVE_X100, 10000));
    if (cmd->brk_fric_daNm < fric_daNm) {
        cmd->brk_fric_daNm = fric_daNm;
    }
}

/*@ assigns \nothing; */
static uint8_t changed(const vcu_outputs_t *a, const vcu_outputs_t *b)
{
    return (uint8_t)((a->tm_trq_dNm != b->tm_trq_dNm) || (a->isg_trq_dNm != b->isg_trq_dNm) ||
                     (a->eng_trq_dNm != b->eng_trq_dNm) || (a->eng_spd_req_rpm != b->eng_spd_req_rpm) ||
                     (a->brk_fric_daNm != b->brk_fric_daNm) || (a->eng_on != b->eng_on) ||
                     (a->clutch_closed != b->clutch_closed));
}

/*@ requires rule < VCU_SAFETY_RULES;
    requires \separated(s, before, after);
    assigns s->hits[rule]; */
static void count_hit(vcu_safety_t *s, uint32_t rule, const vcu_outputs_t *before, const vcu_outputs_t *after)
{
    if ((changed(before, after) != 0u) && (s->hits[rule] < UINT32_MAX)) {
        s->hits[rule]++;
    }
}

/*@ assigns h[0 .. 2]; */
static void push_hist(int16_t h[HIST_LEN], int16_t x)
{
    h[2] = h[1];
    h[1] = h[0];
    h[0] = x;
}

void vcu_safety_tx(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, vcu_outputs_t *cmd)
{
    const vcu_outputs_t proposed = *cmd;
    const uint8_t pedal_ok = has(in, VCU_SRC_PEDAL);
    const uint8_t released = (uint8_t)((pedal_ok != 0u) && (in->acc_pedal_pml <= cal->pedal_deadband_pml));
    monitor_torques(s, cal, in, released);
    monitor_engine_speed(s, cal, in, released);
    note_press(s->trq_fault, &s->trq_fault_pressed, pedal_ok, released);
    note_press(s->eng_spd_fault, &s->eng_spd_fault_pressed, pedal_ok, released);
    vcu_outputs_t before = *cmd;

    /* R5: safe stop (the strategy's, or what the layer sees) and the release latch. */
    const uint8_t stop =
        (uint8_t)(((cmd->fault_flags & VCU_F_SAFE_STOP) != 0u) || (has(in, VCU_SRC_TM) == 0u) ||
                  (has(in, VCU_SRC_BMS) == 0u) || (s->trq_fault != 0u));
    if (stop != 0u) {
        safe_stop(cmd);
        s->release_wait = 1u;
        cmd->fault_flags |= VCU_F_SAFE_STOP;
    }
    const uint8_t drive_ok = (uint8_t)((pedal_ok != 0u) && (s->release_wait == 0u) && (s->acc_fault == 0u) &&
                                       (s->brake_override == 0u));
    if (drive_ok == 0u) {
        no_drive_torque(cmd);
    }
    count_hit(s, VCU_R_DRIVER, &before, cmd);

    /* R1: brake priority. The held brake value counts while the pedal frame is lost. */
    before = *cmd;
    const uint16_t brk = s->brk_held_pml;
    if ((brk > cal->pedal_deadband_pml) || (s->brake_override != 0u)) {
        no_drive_torque(cmd);
    }
    count_hit(s, VCU_R_BRAKE_PRIORITY, &before, cmd);

    /* R3: regenerative torque only while rolling forward. */
    before = *cmd;
    if ((cmd->tm_trq_dNm < 0) && (in->tm_spd_rpm <= cal->regen_spd_min_rpm)) {
        cmd->tm_trq_dNm = 0;
    }
    count_hit(s, VCU_R_DIRECTION, &before, cmd);

    before = *cmd;
    rule_engine_speed(s, cal, in, cmd);
    count_hit(s, VCU_R_ENGINE_SPEED, &before, cmd);

    before = *cmd;
    rule_limits(cal, in, cmd);
    apu_balance(cmd);
    count_hit(s, VCU_R_LIMITS, &before, cmd);

    /* The rate before the battery: a slower drive motor must not leave the APU's
     * surplus charging beyond the limit. */
    before = *cmd;
    rule_rate(s, cal, cmd);
    count_hit(s, VCU_R_RATE, &before, cmd);

    before = *cmd;
    rule_battery(cal, in, cmd);
    /* Less regeneration raises the torque at the wheels: with the clutch closed, the
     * engine gives back what R8 allows no more (this leaves the battery as it is). */
    rule_rate_engine(s, cal, cmd);
    count_hit(s, VCU_R_BATTERY, &before, cmd);

    /* The rules repair the proposal one after another; the final command is checked
     * against them all, and if a repair undid another the safe command goes out. */
    if (vcu_safety_rules_hold(s, cal, in, cmd) == 0u) {
        cmd->tm_trq_dNm = 0;
        cmd->isg_trq_dNm = 0;
        cmd->eng_trq_dNm = 0;
        cmd->clutch_closed = 0u;
        if (s->hits[VCU_R_FALLBACK] < UINT32_MAX) {
            s->hits[VCU_R_FALLBACK]++;
        }
    }

    /* Last: whatever the rules above took from regeneration, friction gives. */
    before = *cmd;
    rule_friction(cal, in, brk, cmd);
    count_hit(s, VCU_R_FRICTION, &before, cmd);

    if (s->release_wait != 0u) {
        cmd->fault_flags |= VCU_F_DRIVER_RELEASE;
    }
    if (s->trq_fault != 0u) {
        cmd->fault_flags |= VCU_F_TORQUE_MON;
    }
    if (s->eng_spd_fault != 0u) {
        cmd->fault_flags |= VCU_F_ENG_SPEED_IMPLAUSIBLE;
    }
    if (changed(&proposed, cmd) != 0u) {
        cmd->fault_flags |= VCU_F_SAFETY_CLAMP;
    }
    if (cmd->clutch_closed == 0u) {
        s->clutch_steps = 0u;
    } else if (s->clutch_steps < UINT8_MAX) {
        s->clutch_steps++;
    } else {
        /* saturated */
    }
    s->clutch_prev = cmd->clutch_closed;
    s->drive_prev_dNm = vcu_max_i32(wheel_drive_dNm(cmd), 0);
    push_hist(s->tm_hist_dNm, cmd->tm_trq_dNm);
    push_hist(s->isg_hist_dNm, cmd->isg_trq_dNm);
    push_hist(s->eng_hist_dNm, cmd->eng_trq_dNm);
}
