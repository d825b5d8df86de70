/* The harness's model, rule checks and operation interpreter (fuzz_vcu.h). */
#include "fuzz_vcu.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gen/phsb_can.h"
#include "gen/vcu_maps_gen.h"

#define PEDAL_MAX_PML 1000u
#define FRAME_BUF_LEN 256u /* any uint8_t dlc fits */
#define TX_MAX        8u

/* The received messages in selector order, with the source bit each one feeds
 * (vcu_core.h). Selectors 9..13: identifiers the VCU knows but must not accept. */
static const phsb_msg_index_t rx_msg[FZ_RX_COUNT] = {
    PHSB_MSG_DRV_PEDAL,  PHSB_MSG_CHS_SPEED,  PHSB_MSG_TMC_STATUS, PHSB_MSG_TMC_LIMITS, PHSB_MSG_ISG_STATUS,
    PHSB_MSG_ISG_LIMITS, PHSB_MSG_ECU_STATUS, PHSB_MSG_BMS_STATUS, PHSB_MSG_BMS_LIMITS};
static const uint16_t rx_src[FZ_RX_COUNT] = {VCU_SRC_PEDAL,  VCU_SRC_SPEED, VCU_SRC_TM,
                                             VCU_SRC_TM_LIM, VCU_SRC_ISG,   VCU_SRC_ISG_LIM,
                                             VCU_SRC_ENG,    VCU_SRC_BMS,   VCU_SRC_BMS_LIM};
static const phsb_msg_index_t other_msg[5] = {PHSB_MSG_RIG_SYNC, PHSB_MSG_VCU_PTCMD, PHSB_MSG_VCU_AUXCMD,
                                              PHSB_MSG_VCU_STATUS, PHSB_MSG_VCU_DIAG};

enum { K_PEDAL = 0, K_SPEED, K_TM, K_TM_LIM, K_ISG, K_ISG_LIM, K_ENG, K_BMS, K_BMS_LIM };

static const char *const violation_names[FZ_V_COUNT] = {
    "R1 brake priority", "R2 friction brake", "R3 direction",       "R4 engine speed / clutch",
    "R5 driver release", "R6 machine limits", "R7 battery limits",  "R8 drive torque rate",
    "SAFE_STOP",         "supervision model", "transmitted frames", "API contract"};

const char *fz_violation_name(uint32_t bit_index)
{
    return (bit_index < FZ_V_COUNT) ? violation_names[bit_index] : "?";
}

/* ---- reporting ---------------------------------------------------------------- */

static void dump_state(const fz_ctx_t *c, const vcu_outputs_t *o)
{
    const fz_model_t *m = &c->m;
    const vcu_inputs_t *i = &m->img;
    fprintf(stderr,
            "  task %u, t %u ms; model valid 0x%03x\n"
            "  inputs: acc %u brk %u (held %u) chg %u | v %u c01kmh | tm_spd %d rpm, eng_spd %d rpm\n"
            "          tm lim +%u/-%u, isg lim +%u/-%u dNm | soc %u | bms dis %u chg %u hW\n"
            "          act tm %d isg %d eng %d dNm\n"
            "  latches: release_wait %u acc_fault %u override %u; prev clutch %u, prev drive %d dNm\n",
            (unsigned)m->tasks, (unsigned)m->time_ms, (unsigned)i->valid, (unsigned)i->acc_pedal_pml,
            (unsigned)i->brk_pedal_pml, (unsigned)m->brk_held_pml, (unsigned)i->charge_event,
            (unsigned)i->veh_spd_c01kmh, i->tm_spd_rpm, i->eng_spd_rpm, (unsigned)i->tm_trq_mot_max_dNm,
            (unsigned)i->tm_trq_gen_max_dNm, (unsigned)i->isg_trq_mot_max_dNm,
            (unsigned)i->isg_trq_gen_max_dNm, (unsigned)i->soc_c01pct, (unsigned)i->p_dis_max_hW,
            (unsigned)i->p_chg_max_hW, i->tm_trq_act_dNm, i->isg_trq_act_dNm, i->eng_trq_act_dNm,
            (unsigned)m->release_wait, (unsigned)m->acc_fault, (unsigned)m->override,
            (unsigned)m->prev_clutch, (int)m->prev_drive_dNm);
    if (o != NULL) {
        fprintf(stderr,
                "  outputs: tm %d isg %d eng %d dNm, eng_on %u, eng_spd_req %u, clutch %u, fric %u daNm\n"
                "           energy %u work %u sub %u flags 0x%08x td %d dNm\n",
                o->tm_trq_dNm, o->isg_trq_dNm, o->eng_trq_dNm, (unsigned)o->eng_on,
                (unsigned)o->eng_spd_req_rpm, (unsigned)o->clutch_closed, (unsigned)o->brk_fric_daNm,
                (unsigned)o->energy_mode, (unsigned)o->work_mode, (unsigned)o->series_sub,
                (unsigned)o->fault_flags, (int)o->td_dNm);
    }
}

/* FUZZ_WAIVE (environment): a comma-separated list of rules (R1..R8) whose violations
 * are reported once per process instead of aborting, so that a long run can look past
 * a finding already reported to the core's owner (give it its own known-finding test
 * in the check if the rest of the rule is to stay armed). Empty by default: `make fuzz`
 * fails on everything. The self-test ignores it. */
static uint8_t waived(uint32_t bit_index)
{
    static const char *const tokens[8] = {"R1", "R2", "R3", "R4", "R5", "R6", "R7", "R8"};
    const char *w = getenv("FUZZ_WAIVE");
    if ((w == NULL) || (bit_index >= 8u)) {
        return 0u;
    }
    while (*w != '\0') {
        const char *end = strchr(w, ',');
        const size_t len = (end != NULL) ? (size_t)(end - w) : strlen(w);
        if ((len == 2u) && (strncmp(w, tokens[bit_index], 2u) == 0)) {
            return 1u;
        }
        w += len;
        w += (*w == ',') ? 1 : 0;
    }
    return 0u;
}

#if defined(__GNUC__)
__attribute__((format(printf, 4, 5)))
#endif
static void
violation(fz_ctx_t *c, uint32_t bit_index, const vcu_outputs_t *o, const char *fmt, ...)
{
    static uint32_t waived_seen;
    if ((c->abort_on_violation != 0u) && (waived(bit_index) != 0u)) {
        if ((waived_seen & (1u << bit_index)) == 0u) {
            waived_seen |= 1u << bit_index;
            fprintf(stderr, "fuzz_vcu: waived (FUZZ_WAIVE) %s, first seen at task %u\n",
                    violation_names[bit_index], (unsigned)c->m.tasks);
        }
        return;
    }
    c->found |= 1u << bit_index;
    c->found_count[bit_index]++;
    if ((c->abort_on_violation == 0u) && (c->verbose == 0u)) {
        return;
    }
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "fuzz_vcu: VIOLATION %s: ", violation_names[bit_index]);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    dump_state(c, o);
    if (c->abort_on_violation != 0u) {
        abort(); /* libFuzzer saves the input as crash-*; the message names the rule */
    }
}

/* ---- end-to-end protection, written out here rather than taken from the core ---- */

/* CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over the identifier's two low
 * bytes and data[0..dlc-2]. The table is computed here from the polynomial, bit by
 * bit, rather than taken from vcu_e2e.c: an independent statement of the same CRC
 * (and table-driven because the harness computes it for every frame). */
static uint8_t crc_table[256];
static uint8_t crc_ready;

static void crc_init(void)
{
    for (uint32_t i = 0u; i < 256u; i++) {
        uint32_t crc = i;
        for (uint32_t b = 0u; b < 8u; b++) {
            crc = ((crc & 0x80u) != 0u) ? ((crc << 1) ^ 0x1Du) : (crc << 1);
        }
        crc_table[i] = (uint8_t)(crc & 0xFFu);
    }
    crc_ready = 1u;
}

static uint8_t crc8(uint32_t id, const uint8_t *data, uint8_t dlc)
{
    if (crc_ready == 0u) {
        crc_init();
    }
    uint8_t crc = 0xFFu;
    crc = crc_table[crc ^ (uint8_t)(id & 0xFFu)];
    crc = crc_table[crc ^ (uint8_t)((id >> 8) & 0xFFu)];
    for (uint32_t i = 0u; (i + 1u) < dlc; i++) {
        crc = crc_table[crc ^ data[i]];
    }
    return (uint8_t)(crc ^ 0xFFu);
}

static void seal(uint32_t id, uint8_t *data, uint8_t dlc, uint8_t counter)
{
    data[dlc - 2u] = (uint8_t)((data[dlc - 2u] & 0x0Fu) | ((counter & 0x0Fu) << 4));
    data[dlc - 1u] = crc8(id, data, dlc);
}

/* ---- the model of the receive side (docs/faults.md) ------------------------------ */

static int32_t rx_index(uint32_t id)
{
    for (uint32_t k = 0u; k < FZ_RX_COUNT; k++) {
        if (phsb_msgs[rx_msg[k]].id == id) {
            return (int32_t)k;
        }
    }
    return -1;
}

static uint32_t timeout_ms(const fz_model_t *m, uint32_t k)
{
    return (uint32_t)phsb_msgs[rx_msg[k]].cycle_ms * m->cal->rx_timeout_cycles;
}

/* Decode an accepted frame into the model's image; 0 when its content reports a
 * component fault (the source then counts as lost although the frame arrived). */
static uint8_t decode(fz_model_t *m, uint32_t k, const uint8_t *d)
{
    uint8_t buf[8] = {0};
    memcpy(buf, d, phsb_msgs[rx_msg[k]].dlc);
    vcu_inputs_t *in = &m->img;
    switch (k) {
    case K_PEDAL: {
        phsb_drv_pedal_t x;
        phsb_drv_pedal_unpack(&x, buf);
        in->acc_pedal_pml = x.acc_pedal_pml;
        in->brk_pedal_pml = x.brk_pedal_pml;
        in->charge_event = x.charge_event;
        return 1u;
    }
    case K_SPEED: {
        phsb_chs_speed_t x;
        phsb_chs_speed_unpack(&x, buf);
        in->veh_spd_c01kmh = x.veh_spd_c01kmh;
        return 1u;
    }
    case K_TM: {
        phsb_tmc_status_t x;
        phsb_tmc_status_unpack(&x, buf);
        in->tm_spd_rpm = x.tm_spd_rpm;
        in->tm_trq_act_dNm = x.tm_trq_act_dNm;
        return (uint8_t)(x.tm_fault == 0u);
    }
    case K_TM_LIM: {
        phsb_tmc_limits_t x;
        phsb_tmc_limits_unpack(&x, buf);
        in->tm_trq_mot_max_dNm = x.tm_trq_mot_max_dNm;
        in->tm_trq_gen_max_dNm = x.tm_trq_gen_max_dNm;
        return 1u;
    }
    case K_ISG: {
        phsb_isg_status_t x;
        phsb_isg_status_unpack(&x, buf);
        in->isg_trq_act_dNm = x.isg_trq_act_dNm;
        return (uint8_t)(x.isg_fault == 0u);
    }
    case K_ISG_LIM: {
        phsb_isg_limits_t x;
        phsb_isg_limits_unpack(&x, buf);
        in->isg_trq_mot_max_dNm = x.isg_trq_mot_max_dNm;
        in->isg_trq_gen_max_dNm = x.isg_trq_gen_max_dNm;
        return 1u;
    }
    case K_ENG: {
        phsb_ecu_status_t x;
        phsb_ecu_status_unpack(&x, buf);
        /* the signal is unsigned 16-bit; the image holds int16 (saturated) */
        in->eng_spd_rpm = (int16_t)((x.eng_spd_rpm > 32767u) ? 32767u : x.eng_spd_rpm);
        in->eng_trq_act_dNm = x.eng_trq_act_dNm;
        return 1u;
    }
    case K_BMS: {
        phsb_bms_status_t x;
        phsb_bms_status_unpack(&x, buf);
        in->soc_c01pct = x.soc_c01pct;
        return 1u;
    }
    default: {
        phsb_bms_limits_t x;
        phsb_bms_limits_unpack(&x, buf);
        in->p_dis_max_hW = x.p_dis_max_hW;
        in->p_chg_max_hW = x.p_chg_max_hW;
        return 1u;
    }
    }
}

/* A frame counted bad: 0, dropped. */
static uint8_t model_bad_frame(fz_model_t *m, fz_slot_t *s)
{
    m->n_bad_e2e++;
    s->bad_run = (s->bad_run < 255u) ? (uint8_t)(s->bad_run + 1u) : s->bad_run;
    return 0u;
}

/* The model's verdict on a frame: 1 accepted, 0 dropped (and counted unless it is a
 * reference or waits to be trusted). */
static uint8_t model_rx(fz_model_t *m, uint32_t id, const uint8_t *data, uint8_t dlc)
{
    const int32_t k = rx_index(id);
    if (k < 0) {
        m->n_unknown++;
        return 0u;
    }
    const phsb_msg_info_t *info = &phsb_msgs[rx_msg[k]];
    fz_slot_t *s = &m->slot[k];
    if ((data == NULL) || (dlc != info->dlc)) {
        m->n_bad_length++;
        return 0u;
    }
    s->have_payload = 1u;
    memcpy(s->payload, data, dlc);
    if (info->e2e != 0u) {
        /* docs/faults.md's rules, in their own order and with a clock of their own
         * rather than vcu_can.c's: a foreign frame (bad checksum) changes nothing but
         * the bad-frame counts; an authentic one after a silence longer than the
         * timeout is the new reference; then a repeated or older one is stale, one
         * 4 to 8 ahead re-synchronises and asks 16 - max_step in sequence, one in
         * sequence counts down what is still asked. */
        const uint8_t counter = (uint8_t)(data[dlc - 2u] >> 4);
        const uint32_t max_step = m->cal->e2e_max_counter_step;
        if (data[dlc - 1u] != crc8(id, data, dlc)) {
            return model_bad_frame(m, s);
        }
        const uint8_t silent =
            (uint8_t)((s->have_ref == 0u) || ((m->clock_ms - s->last_auth_ms) > timeout_ms(m, (uint32_t)k)));
        s->have_ref = 1u;
        s->last_auth_ms = m->clock_ms;
        const uint32_t step = (uint32_t)(counter - s->last_counter) & 0x0Fu;
        if (silent != 0u) {
            s->last_counter = counter;
            s->need = 1u;
            return 0u; /* the reference: dropped, not counted */
        }
        if ((step == 0u) || (step > 8u)) {
            return model_bad_frame(m, s); /* repeated or older */
        }
        s->last_counter = counter;
        if (step > max_step) {
            s->need = (uint8_t)(16u - max_step);
            return model_bad_frame(m, s); /* ahead */
        }
        if (s->need > 0u) {
            s->need--;
        }
        if (s->need > 0u) {
            return 0u; /* in sequence, not yet trusted */
        }
    }
    s->bad_run = (decode(m, (uint32_t)k, data) != 0u) ? 0u : 255u;
    s->age_ms = 0u;
    s->seen = 1u;
    return 1u;
}

static void model_age(fz_model_t *m, uint64_t ms)
{
    for (uint32_t k = 0u; k < FZ_RX_COUNT; k++) {
        const uint64_t a = (uint64_t)m->slot[k].age_ms + ms;
        m->slot[k].age_ms = (uint16_t)((a > 65535u) ? 65535u : a);
    }
}

static uint16_t model_valid(const fz_model_t *m)
{
    uint16_t valid = 0u;
    for (uint32_t k = 0u; k < FZ_RX_COUNT; k++) {
        const fz_slot_t *s = &m->slot[k];
        if ((s->seen != 0u) && (s->age_ms <= timeout_ms(m, k)) && (s->bad_run < m->cal->e2e_fault_frames)) {
            valid |= rx_src[k];
        }
    }
    return valid;
}

/* ---- the rules -------------------------------------------------------------------- */

static int32_t wheel_drive(const vcu_outputs_t *o)
{
    return (int32_t)o->tm_trq_dNm +
           ((o->clutch_closed != 0u) ? ((int32_t)o->eng_trq_dNm + o->isg_trq_dNm) : 0);
}

/* Positive torque towards the wheels: the drive motor, or with the clutch closed the
 * engine or a motoring ISG. */
static uint8_t drives(const vcu_outputs_t *o)
{
    return (uint8_t)((o->tm_trq_dNm > 0) ||
                     ((o->clutch_closed != 0u) && ((o->eng_trq_dNm != 0) || (o->isg_trq_dNm > 0))));
}

/* Upper bound of the engine's full-load curve at n (the table is data; the
 * interpolation here rounds up, so it is never stricter than any rounding of it). */
static int32_t full_load_max(int32_t n)
{
    const vcu_lut_t *t = &vcu_map_eng_full;
    const uint32_t last = (uint32_t)t->n - 1u;
    if (n <= t->x[0]) {
        return t->y[0];
    }
    if (n >= t->x[last]) {
        return t->y[last];
    }
    uint32_t i = 1u;
    while (n > t->x[i]) {
        i++;
    }
    const int64_t dx = (int64_t)t->x[i] - t->x[i - 1u];
    const int64_t num = ((int64_t)t->y[i] - t->y[i - 1u]) * ((int64_t)n - t->x[i - 1u]);
    const int64_t q = num / dx + (((num % dx) != 0) && (num > 0) ? 1 : 0);
    return (int32_t)(t->y[i - 1u] + q);
}

/* Electric power (W, > 0 drawn from the battery) of a machine at a shaft torque and
 * speed, with the calibration's efficiency: the quantity the BMS limits bound. */
static double elec_W(int32_t trq_dNm, int32_t rpm, const vcu_calib_t *cal)
{
    const double mech = (double)trq_dNm * 0.1 * (double)rpm * (2.0 * 3.14159265358979323846 / 60.0);
    return (mech > 0.0) ? mech * 100.0 / cal->eta_elec_pct : mech * cal->eta_elec_pct / 100.0;
}

static void check_rules(fz_ctx_t *c, const vcu_inputs_t *in, const vcu_outputs_t *o)
{
    const fz_model_t *m = &c->m;
    const vcu_calib_t *cal = m->cal;
    const int32_t shaft = in->tm_spd_rpm;
    const uint8_t braking = (uint8_t)((m->brk_held_pml > cal->pedal_deadband_pml) || (m->override != 0u));

    /* SAFE_STOP: drive motor or battery status lost */
    if (((in->valid & VCU_SRC_TM) == 0u) || ((in->valid & VCU_SRC_BMS) == 0u)) {
        if ((o->tm_trq_dNm != 0) || (o->isg_trq_dNm != 0) || (o->eng_trq_dNm != 0) || (o->eng_on != 0u) ||
            (o->clutch_closed != 0u) || ((o->fault_flags & VCU_F_SAFE_STOP) == 0u)) {
            violation(c, 8u, o, "TMC_Status or BMS_Status lost, yet torque, engine or clutch commanded");
        }
    }
    /* R1 */
    if ((braking != 0u) && (drives(o) != 0u)) {
        violation(c, 0u, o, "brake pressed (held %u pml, override %u) but drive torque commanded",
                  (unsigned)m->brk_held_pml, (unsigned)m->override);
    }
    /* R2 */
    if (m->brk_held_pml > cal->pedal_deadband_pml) {
        const int64_t demand = ((int64_t)m->brk_held_pml * cal->brk_trq_max_Nm) / 100;
        const int64_t regen = (wheel_drive(o) < 0) ? -(int64_t)wheel_drive(o) : 0;
        const int64_t fric = (demand > regen) ? demand - regen : 0;
        int64_t need = (fric * VCU_MAP_FINAL_DRIVE_X100) / 10000;
        need = (need > 65535) ? 65535 : need;
        if ((int64_t)o->brk_fric_daNm < need) {
            violation(c, 1u, o, "friction %u daNm < pedal demand %lld dNm - regen %lld dNm = %lld daNm",
                      (unsigned)o->brk_fric_daNm, (long long)demand, (long long)regen, (long long)need);
        }
    }
    /* R3 */
    if ((o->tm_trq_dNm < 0) && (shaft <= cal->regen_spd_min_rpm)) {
        violation(c, 2u, o, "negative motor torque at shaft speed %d rpm <= %d", (int)shaft,
                  (int)cal->regen_spd_min_rpm);
    }
    /* R4 */
    if ((o->clutch_closed != 0u) && (m->prev_clutch == 0u) && (shaft < cal->eng_spd_min_rpm)) {
        violation(c, 3u, o, "clutch closing at shaft %d rpm < %d", (int)shaft, (int)cal->eng_spd_min_rpm);
    }
    if ((o->clutch_closed != 0u) && (m->prev_clutch != 0u) && (shaft < cal->clutch_hold_min_rpm)) {
        violation(c, 3u, o, "clutch held closed at shaft %d rpm < %d", (int)shaft,
                  (int)cal->clutch_hold_min_rpm);
    }
    if (o->eng_trq_dNm > 0) {
        const uint8_t ecu_ok =
            (uint8_t)(((in->valid & VCU_SRC_ENG) != 0u) && (in->eng_spd_rpm >= cal->eng_spd_min_rpm));
        if ((ecu_ok == 0u) || ((o->clutch_closed != 0u) && (shaft < cal->eng_spd_min_rpm))) {
            violation(c, 3u, o, "engine torque with ECU %s at %d rpm, clutch %u, shaft %d rpm (min %d)",
                      ((in->valid & VCU_SRC_ENG) != 0u) ? "fresh" : "lost", (int)in->eng_spd_rpm,
                      (unsigned)o->clutch_closed, (int)shaft, (int)cal->eng_spd_min_rpm);
        }
    }
    /* R5 */
    if (((m->release_wait != 0u) || (m->acc_fault != 0u)) && (drives(o) != 0u)) {
        violation(c, 4u, o, "drive torque before the accelerator was seen released (wait %u, range %u)",
                  (unsigned)m->release_wait, (unsigned)m->acc_fault);
    }
    /* R6 */
    {
        const uint8_t tl = (uint8_t)((in->valid & VCU_SRC_TM_LIM) != 0u);
        const int32_t tm_hi = (tl != 0u) ? (int32_t)in->tm_trq_mot_max_dNm : 0;
        const int32_t tm_lo = (tl != 0u) ? -(int32_t)in->tm_trq_gen_max_dNm : 0;
        if ((o->tm_trq_dNm > tm_hi) || (o->tm_trq_dNm < tm_lo)) {
            violation(c, 5u, o, "drive motor %d dNm outside [%d, %d]", o->tm_trq_dNm, (int)tm_lo, (int)tm_hi);
        }
        const uint8_t il = (uint8_t)((in->valid & VCU_SRC_ISG_LIM) != 0u);
        const int32_t isg_hi = (il != 0u) ? (int32_t)in->isg_trq_mot_max_dNm : 0;
        const int32_t isg_lo = (il != 0u) ? -(int32_t)in->isg_trq_gen_max_dNm : 0;
        if ((o->isg_trq_dNm > isg_hi) || (o->isg_trq_dNm < isg_lo)) {
            violation(c, 5u, o, "ISG %d dNm outside [%d, %d]", o->isg_trq_dNm, (int)isg_lo, (int)isg_hi);
        }
        const int32_t n_eng = (o->clutch_closed != 0u) ? shaft : (int32_t)in->eng_spd_rpm;
        const int32_t eng_hi = full_load_max(n_eng);
        if ((o->eng_trq_dNm < 0) || (o->eng_trq_dNm > eng_hi)) {
            violation(c, 5u, o, "engine %d dNm outside [0, %d] at %d rpm", o->eng_trq_dNm, (int)eng_hi,
                      (int)n_eng);
        }
    }
    /* R7: the ISG turns with the shaft when clutched, else at the APU set-point */
    {
        const uint8_t bl = (uint8_t)((in->valid & VCU_SRC_BMS_LIM) != 0u);
        const double aux = (double)cal->aux_pwr_hW * 100.0;
        double dis = (bl != 0u) ? (double)in->p_dis_max_hW * 100.0 - aux : 0.0;
        dis = (dis > 0.0) ? dis : 0.0;
        const double chg = (bl != 0u) ? (double)in->p_chg_max_hW * 100.0 + aux : 0.0;
        const int32_t n_isg = (o->clutch_closed != 0u) ? shaft : (int32_t)o->eng_spd_req_rpm;
        const double p_tm = elec_W(o->tm_trq_dNm, shaft, cal);
        const double p_isg = elec_W(o->isg_trq_dNm, n_isg, cal);
        const double moved = ((p_tm < 0.0) ? -p_tm : p_tm) + ((p_isg < 0.0) ? -p_isg : p_isg);
        /* the rule's tolerance, plus a little for the core's fixed-point rounding */
        const double tol =
            (double)cal->bms_pwr_tol_hW * 100.0 + moved * cal->bms_pwr_tol_pct / 100.0 + 20.0 + moved * 1e-4;
        const double p = p_tm + p_isg;
        if ((p > dis + tol) || (p < -(chg + tol))) {
            violation(c, 6u, o,
                      "electric power %.0f W (tm %.0f, isg %.0f) outside [-%.0f, %.0f] W + tol %.0f W", p,
                      p_tm, p_isg, chg, dis, tol);
        }
    }
    /* R8 */
    {
        const int32_t drive = wheel_drive(o);
        if (drive > m->prev_drive_dNm + cal->drive_rate_max_dNm_per_step) {
            violation(c, 7u, o, "drive torque %d dNm rose from %d by more than %d", (int)drive,
                      (int)m->prev_drive_dNm, (int)cal->drive_rate_max_dNm_per_step);
        }
    }
}

/* The driver-facing state before this task's check: the brake value held through a
 * pedal loss, the both-pedals override, the accelerator range latch and the release
 * latch (set by anything that cuts torque, cleared by a fresh released accelerator). */
static void update_driver_state(fz_model_t *m)
{
    const vcu_calib_t *cal = m->cal;
    const vcu_inputs_t *in = &m->img;
    const uint8_t pedal = (uint8_t)((in->valid & VCU_SRC_PEDAL) != 0u);
    uint8_t released = 0u;
    if (pedal != 0u) {
        const uint16_t acc = in->acc_pedal_pml;
        const uint16_t brk =
            (in->brk_pedal_pml > PEDAL_MAX_PML) ? (uint16_t)PEDAL_MAX_PML : in->brk_pedal_pml;
        released = (uint8_t)(acc <= cal->pedal_deadband_pml);
        m->brk_held_pml = brk;
        if (acc > PEDAL_MAX_PML) {
            m->acc_fault = 1u;
        } else if (released != 0u) {
            m->acc_fault = 0u;
        }
        if ((acc > cal->pedal_both_pml) && (brk > cal->pedal_both_pml)) {
            m->override = 1u;
        } else if (released != 0u) {
            m->override = 0u;
        }
    }
    const uint16_t needed = VCU_SRC_PEDAL | VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM;
    if (((in->valid & needed) != needed) || (m->acc_fault != 0u)) {
        m->release_wait = 1u;
    } else if (released != 0u) {
        m->release_wait = 0u;
    }
}

/* The core's input image and lost-source bits against the model. */
static void check_supervision(fz_ctx_t *c, uint16_t model_valid_mask, const vcu_outputs_t *o)
{
    const vcu_inputs_t *a = &c->v.rx_in;
    const vcu_inputs_t *b = &c->m.img;
    const uint16_t core_valid = (uint16_t)(~o->fault_flags & VCU_SRC_ALL);
    if (core_valid != model_valid_mask) {
        violation(c, 9u, o, "valid mask: core 0x%03x, model 0x%03x", (unsigned)core_valid,
                  (unsigned)model_valid_mask);
    }
    if ((a->acc_pedal_pml != b->acc_pedal_pml) || (a->brk_pedal_pml != b->brk_pedal_pml) ||
        (a->charge_event != b->charge_event) || (a->veh_spd_c01kmh != b->veh_spd_c01kmh) ||
        (a->tm_spd_rpm != b->tm_spd_rpm) || (a->eng_spd_rpm != b->eng_spd_rpm) ||
        (a->tm_trq_mot_max_dNm != b->tm_trq_mot_max_dNm) ||
        (a->tm_trq_gen_max_dNm != b->tm_trq_gen_max_dNm) ||
        (a->isg_trq_mot_max_dNm != b->isg_trq_mot_max_dNm) ||
        (a->isg_trq_gen_max_dNm != b->isg_trq_gen_max_dNm) || (a->soc_c01pct != b->soc_c01pct) ||
        (a->p_dis_max_hW != b->p_dis_max_hW) || (a->p_chg_max_hW != b->p_chg_max_hW) ||
        (a->tm_trq_act_dNm != b->tm_trq_act_dNm) || (a->isg_trq_act_dNm != b->isg_trq_act_dNm) ||
        (a->eng_trq_act_dNm != b->eng_trq_act_dNm)) {
        violation(c, 9u, o, "the core's decoded input image differs from the model's");
    }
}

static uint8_t tx_sealed_ok(const vcu_frame_t *f, uint8_t expect_counter)
{
    return (uint8_t)((f->data[f->dlc - 1u] == crc8(f->id, f->data, f->dlc)) &&
                     ((f->data[f->dlc - 2u] >> 4) == expect_counter));
}

/* What goes on the bus is what the rules were checked on, sealed and in sequence. */
static void check_tx(fz_ctx_t *c, const vcu_outputs_t *o)
{
    fz_model_t *m = &c->m;
    vcu_frame_t fr[TX_MAX];
    const int32_t got = vcu_tx_frames(&c->v, fr, TX_MAX);
    const uint32_t n = (got > 0) ? (uint32_t)got : 0u; /* < 0: an error, caught below */
    vcu_frame_t extra;
    if (vcu_tx_pop(&c->v, &extra) != 0) {
        violation(c, 10u, o, "transmit queue not empty after %u frames", (unsigned)n);
    }
    if (c->tamper == FZ_T_TX) {
        fr[0].data[0] ^= 0x01u;
    }
    if (((n != 2u) && (n != 4u)) || (fr[0].id != PHSB_VCU_PTCMD_ID) || (fr[0].dlc != PHSB_VCU_PTCMD_DLC) ||
        (fr[1].id != PHSB_VCU_AUXCMD_ID) || (fr[1].dlc != PHSB_VCU_AUXCMD_DLC)) {
        violation(c, 10u, o, "%u frames, first ids 0x%x 0x%x", (unsigned)n, (n > 0u) ? fr[0].id : 0u,
                  (n > 1u) ? fr[1].id : 0u);
        return;
    }
    if ((tx_sealed_ok(&fr[0], m->tx_counter_pt) == 0u) || (tx_sealed_ok(&fr[1], m->tx_counter_aux) == 0u)) {
        violation(c, 10u, o, "command frames: bad checksum or alive counter (expected %u, %u)",
                  (unsigned)m->tx_counter_pt, (unsigned)m->tx_counter_aux);
    }
    m->tx_counter_pt = (uint8_t)((m->tx_counter_pt + 1u) & 0x0Fu);
    m->tx_counter_aux = (uint8_t)((m->tx_counter_aux + 1u) & 0x0Fu);
    phsb_vcu_ptcmd_t pt;
    phsb_vcu_ptcmd_unpack(&pt, fr[0].data);
    if ((pt.tm_trq_req_dNm != o->tm_trq_dNm) || (pt.isg_trq_req_dNm != o->isg_trq_dNm) ||
        (pt.eng_trq_req_dNm != o->eng_trq_dNm) || (pt.eng_on_req != o->eng_on) ||
        (pt.clutch_req != o->clutch_closed)) {
        violation(c, 10u, o, "VCU_PtCmd carries tm %d isg %d eng %d on %u clutch %u", pt.tm_trq_req_dNm,
                  pt.isg_trq_req_dNm, pt.eng_trq_req_dNm, (unsigned)pt.eng_on_req, (unsigned)pt.clutch_req);
    }
    phsb_vcu_auxcmd_t aux;
    phsb_vcu_auxcmd_unpack(&aux, fr[1].data);
    if ((aux.brk_fric_req_daNm != o->brk_fric_daNm) || (aux.eng_spd_req_rpm != o->eng_spd_req_rpm) ||
        (aux.energy_mode != o->energy_mode) || (aux.work_mode != o->work_mode) ||
        (aux.series_sub != o->series_sub)) {
        violation(c, 10u, o, "VCU_AuxCmd carries fric %u spd %u modes %u/%u/%u",
                  (unsigned)aux.brk_fric_req_daNm, (unsigned)aux.eng_spd_req_rpm, (unsigned)aux.energy_mode,
                  (unsigned)aux.work_mode, (unsigned)aux.series_sub);
    }
    if (n == 4u) {
        phsb_vcu_status_t st;
        phsb_vcu_status_unpack(&st, fr[2].data);
        if ((fr[2].id != PHSB_VCU_STATUS_ID) || (fr[3].id != PHSB_VCU_DIAG_ID) ||
            (st.fault_flags != o->fault_flags) || (st.soc_used_c01pct != o->soc_used_c01pct)) {
            violation(c, 10u, o, "VCU_Status/VCU_Diag: ids 0x%x 0x%x, flags 0x%08x", fr[2].id, fr[3].id,
                      (unsigned)st.fault_flags);
        }
    }
}

static void apply_tamper(const fz_ctx_t *c, vcu_inputs_t *view, vcu_outputs_t *o)
{
    const fz_model_t *m = &c->m;
    const vcu_calib_t *cal = m->cal;
    const int32_t shaft = view->tm_spd_rpm;
    switch (c->tamper) {
    case FZ_T_R1:
        if ((m->brk_held_pml > cal->pedal_deadband_pml) || (m->override != 0u)) {
            o->tm_trq_dNm = 1;
        }
        break;
    case FZ_T_R2:
        if (m->brk_held_pml > cal->pedal_deadband_pml + 20u) {
            o->brk_fric_daNm = 0u;
        }
        break;
    case FZ_T_R3:
        if (shaft <= cal->regen_spd_min_rpm) {
            o->tm_trq_dNm = -1;
        }
        break;
    case FZ_T_R4:
        if ((m->prev_clutch == 0u) && (shaft < cal->eng_spd_min_rpm)) {
            o->clutch_closed = 1u;
        }
        break;
    case FZ_T_R5:
        if ((m->release_wait != 0u) || (m->acc_fault != 0u)) {
            o->tm_trq_dNm = 1;
        }
        break;
    case FZ_T_R6:
        if (((view->valid & VCU_SRC_TM_LIM) != 0u) && (view->tm_trq_mot_max_dNm < 32767u)) {
            o->tm_trq_dNm = (int16_t)(view->tm_trq_mot_max_dNm + 1u);
        }
        break;
    case FZ_T_R7:
        view->p_dis_max_hW = 0u; /* the checker believes the battery gives nothing */
        view->p_chg_max_hW = 0u;
        break;
    case FZ_T_R8: {
        const int32_t want = m->prev_drive_dNm + cal->drive_rate_max_dNm_per_step + 1 -
                             ((o->clutch_closed != 0u) ? ((int32_t)o->eng_trq_dNm + o->isg_trq_dNm) : 0);
        if ((want > 0) && (want <= 32767)) {
            o->tm_trq_dNm = (int16_t)want;
        }
        break;
    }
    case FZ_T_SAFE:
        view->valid &= (uint16_t)~VCU_SRC_TM;
        break;
    default:
        break;
    }
}

static void fz_task(fz_ctx_t *c)
{
    fz_model_t *m = &c->m;
    if (m->tasks >= FZ_TASK_BUDGET) {
        return;
    }
    m->tasks++;
    if (vcu_task_10ms(&c->v) != VCU_OK) {
        violation(c, 11u, NULL, "vcu_task_10ms failed on an initialised context");
        return;
    }
    model_age(m, 10u);
    m->time_ms += 10u;
    m->clock_ms += 10u; /* silences count the tasks that ran, not missed periods */
    m->img.valid = model_valid(m);
    vcu_outputs_t out;
    if (vcu_last_outputs(&c->v, &out) != VCU_OK) {
        violation(c, 11u, NULL, "vcu_last_outputs failed");
        return;
    }
    check_tx(c, &out);
    check_supervision(
        c, (c->tamper == FZ_T_SUPERVISION) ? (uint16_t)(m->img.valid ^ VCU_SRC_PEDAL) : m->img.valid, &out);
    update_driver_state(m);
    vcu_inputs_t view = m->img;
    vcu_outputs_t chk = out;
    apply_tamper(c, &view, &chk);
    check_rules(c, &view, &chk);
    /* after the check: the core's own torque cuts also need the driver's release */
    if ((out.fault_flags & (VCU_F_SAFE_STOP | VCU_F_TORQUE_MON)) != 0u) {
        m->release_wait = 1u;
    }
    m->prev_clutch = out.clutch_closed;
    const int32_t d = wheel_drive(&out);
    m->prev_drive_dNm = (d > 0) ? d : 0;
}

static void fz_frame(fz_ctx_t *c, uint32_t id, const uint8_t *data, uint8_t dlc, uint8_t batch)
{
    const uint8_t expect = model_rx(&c->m, id, data, dlc);
    if (batch != 0u) {
        vcu_frame_t f;
        memset(&f, 0, sizeof f);
        f.id = (uint16_t)id;
        f.dlc = dlc;
        if (data != NULL) {
            memcpy(f.data, data, (dlc < 8u) ? dlc : 8u);
        }
        /* vcu_frame_t holds a 16-bit identifier: the model saw the same one */
        const int32_t n = vcu_rx_frames(&c->v, &f, 1u);
        if (n != (int32_t)expect) {
            violation(c, 9u, NULL, "vcu_rx_frames id 0x%x dlc %u: accepted %d, model %u", id, (unsigned)dlc,
                      (int)n, (unsigned)expect);
        }
    } else {
        const int32_t rc = vcu_rx_frame(&c->v, id, data, dlc);
        if (rc != ((expect != 0u) ? VCU_OK : VCU_ERR_REJECTED)) {
            violation(c, 9u, NULL, "vcu_rx_frame id 0x%x dlc %u: rc %d, model %s", id, (unsigned)dlc, (int)rc,
                      (expect != 0u) ? "accepts" : "rejects");
        }
    }
    vcu_rx_stats_t st;
    if ((vcu_rx_stats(&c->v, &st) != VCU_OK) || (st.unknown_id != c->m.n_unknown) ||
        (st.bad_length != c->m.n_bad_length) || (st.bad_e2e != c->m.n_bad_e2e)) {
        violation(c, 9u, NULL, "rx counters: core %u/%u/%u, model %u/%u/%u", (unsigned)st.unknown_id,
                  (unsigned)st.bad_length, (unsigned)st.bad_e2e, (unsigned)c->m.n_unknown,
                  (unsigned)c->m.n_bad_length, (unsigned)c->m.n_bad_e2e);
    }
}

static void fz_missed(fz_ctx_t *c, uint32_t periods)
{
    if (vcu_tick_missed(&c->v, periods) != VCU_OK) {
        violation(c, 11u, NULL, "vcu_tick_missed failed");
    }
    model_age(&c->m, (uint64_t)periods * 10u);
    c->m.time_ms += periods * 10u;
}

/* ---- context ---------------------------------------------------------------------- */

void fz_ctx_open(fz_ctx_t *c, const vcu_calib_t *cal)
{
    memset(c, 0, sizeof *c);
    c->cal = (cal != NULL) ? *cal : vcu_calib_default;
    c->frame_buf = malloc(FRAME_BUF_LEN);
    if (c->frame_buf == NULL) {
        abort();
    }
    c->abort_on_violation = 1u;
}

void fz_ctx_close(fz_ctx_t *c)
{
    free(c->frame_buf);
    c->frame_buf = NULL;
}

int32_t fz_reset(fz_ctx_t *c)
{
    fz_model_t *m = &c->m;
    /* The senders (their counters, their last payloads) outlive a controller reset. */
    fz_slot_t keep[FZ_RX_COUNT];
    uint8_t counters[FZ_SEL_COUNT];
    memcpy(keep, m->slot, sizeof keep);
    memcpy(counters, m->seal_counter, sizeof counters);
    const uint32_t tasks = m->tasks; /* the budget is per input, resets included */
    memset(m, 0, sizeof *m);
    m->tasks = tasks;
    for (uint32_t k = 0u; k < FZ_RX_COUNT; k++) {
        m->slot[k].have_payload = keep[k].have_payload;
        memcpy(m->slot[k].payload, keep[k].payload, sizeof keep[k].payload);
    }
    memcpy(m->seal_counter, counters, sizeof counters);
    m->cal = &c->cal;
    m->release_wait = 1u; /* a reset may come mid-drive with the pedal down */
    return vcu_init(&c->v, &c->cal);
}

/* ---- the operation interpreter ---------------------------------------------------- */

typedef struct {
    const uint8_t *p;
    size_t n;
    size_t i;
} reader_t;

static uint8_t u8(reader_t *r)
{
    return (r->i < r->n) ? r->p[r->i++] : 0u;
}

static uint32_t u16le(reader_t *r)
{
    const uint32_t lo = u8(r);
    return lo | ((uint32_t)u8(r) << 8);
}

static uint32_t u32le(reader_t *r)
{
    const uint32_t lo = u16le(r);
    return lo | (u16le(r) << 16);
}

/* The payload sits at the very end of the heap block, so reading data[dlc] or beyond
 * is a heap overflow that ASan reports. */
static uint8_t *payload_slot(fz_ctx_t *c, uint8_t dlc)
{
    return c->frame_buf + (FRAME_BUF_LEN - dlc);
}

static void op_frame(fz_ctx_t *c, reader_t *r, uint8_t op)
{
    const uint32_t sel = op & 0x0Fu;
    const uint8_t do_seal = (uint8_t)((op & 0x10u) != 0u);
    const uint8_t explicit_dlc = (uint8_t)((op & 0x20u) != 0u);
    const uint32_t mode = (uint32_t)op >> 6; /* 0 direct, 1 batch, 2 direct with counter byte */
    uint32_t id;
    uint8_t dlc = 8u;
    if (sel < FZ_RX_COUNT) {
        id = phsb_msgs[rx_msg[sel]].id;
        dlc = phsb_msgs[rx_msg[sel]].dlc;
    } else if (sel < FZ_RX_COUNT + 5u) {
        id = phsb_msgs[other_msg[sel - FZ_RX_COUNT]].id;
        dlc = phsb_msgs[other_msg[sel - FZ_RX_COUNT]].dlc;
    } else if (sel == 14u) {
        id = u16le(r);
    } else {
        id = u32le(r);
    }
    if (explicit_dlc != 0u) {
        dlc = u8(r);
    }
    const uint8_t counter_byte = (mode == 2u) ? u8(r) : 0u;
    uint8_t *p = payload_slot(c, dlc);
    for (uint32_t i = 0u; i < dlc; i++) {
        p[i] = u8(r);
    }
    if ((do_seal != 0u) && (dlc >= 2u)) {
        const uint8_t ctr = (mode == 2u) ? (uint8_t)(counter_byte & 0x0Fu) : c->m.seal_counter[sel];
        c->m.seal_counter[sel] = (uint8_t)((ctr + 1u) & 0x0Fu);
        seal(id, p, dlc, ctr);
    }
    /* mode 2 with no payload: a NULL data pointer, which the API must refuse cleanly */
    const uint8_t *data = ((mode == 2u) && (dlc == 0u)) ? NULL : p;
    /* The batch form carries 16-bit identifiers: larger ones go the direct way. */
    const uint8_t batch = (uint8_t)((mode == 1u) && (id <= 0xFFFFu));
    fz_frame(c, id, data, dlc, batch);
}

/* Every rx message due now, repeated from its last payload with the next counter:
 * steady driving without spelling out each frame. */
static void hold_step(fz_ctx_t *c)
{
    fz_model_t *m = &c->m;
    for (uint32_t k = 0u; k < FZ_RX_COUNT; k++) {
        const phsb_msg_info_t *info = &phsb_msgs[rx_msg[k]];
        if ((m->slot[k].have_payload == 0u) || ((m->time_ms % info->cycle_ms) != 0u)) {
            continue;
        }
        uint8_t *p = payload_slot(c, info->dlc);
        memcpy(p, m->slot[k].payload, info->dlc);
        if (info->e2e != 0u) {
            const uint8_t ctr = m->seal_counter[k];
            m->seal_counter[k] = (uint8_t)((ctr + 1u) & 0x0Fu);
            seal(info->id, p, info->dlc, ctr);
        }
        fz_frame(c, info->id, p, info->dlc, 0u);
    }
    fz_task(c);
}

/* Every public function with the arguments its contract refuses: each must return
 * its documented error and leave the context as it was (the next task's checks see
 * any damage). */
static void api_misuse(fz_ctx_t *c)
{
    vcu_t *v = &c->v;
    vcu_outputs_t out;
    vcu_frame_t f = {0};
    vcu_rx_stats_t st;
    uint32_t hits[VCU_SAFETY_RULES + 2u] = {0};
    uint16_t ids[FZ_RX_COUNT + 2u] = {0};
    const uint8_t data[8] = {0};
    const uint8_t ok =
        (uint8_t)((vcu_init(NULL, NULL) == VCU_ERR_ARG) && (vcu_step(NULL, &v->rx_in, &out) == VCU_ERR_ARG) &&
                  (vcu_step(v, NULL, &out) == VCU_ERR_ARG) && (vcu_step(v, &v->rx_in, NULL) == VCU_ERR_ARG) &&
                  (vcu_rx_frame(NULL, 0x110u, data, 5u) == VCU_ERR_ARG) &&
                  (vcu_task_10ms(NULL) == VCU_ERR_ARG) && (vcu_tick_missed(NULL, 1u) == VCU_ERR_ARG) &&
                  (vcu_tx_pop(NULL, &f) == VCU_ERR_ARG) && (vcu_tx_pop(v, NULL) == VCU_ERR_ARG) &&
                  (vcu_rx_frames(NULL, &f, 1u) == VCU_ERR_ARG) &&
                  (vcu_rx_frames(v, NULL, 1u) == VCU_ERR_ARG) && (vcu_rx_frames(v, NULL, 0u) == 0) &&
                  (vcu_tx_frames(NULL, &f, 1u) == VCU_ERR_ARG) &&
                  (vcu_tx_frames(v, NULL, 1u) == VCU_ERR_ARG) && (vcu_rx_stats(NULL, &st) == VCU_ERR_ARG) &&
                  (vcu_rx_stats(v, NULL) == VCU_ERR_ARG) && (vcu_last_outputs(NULL, &out) == VCU_ERR_ARG) &&
                  (vcu_last_outputs(v, NULL) == VCU_ERR_ARG) &&
                  (vcu_safety_hits(NULL, hits, 8u) == VCU_ERR_ARG) &&
                  (vcu_safety_hits(v, NULL, 8u) == VCU_ERR_ARG) &&
                  (vcu_safety_hits(v, hits, VCU_SAFETY_RULES + 2u) == (int32_t)VCU_SAFETY_RULES) &&
                  (hits[VCU_SAFETY_RULES] == 0u) && (vcu_rx_ids(NULL, 4u) == 0u) &&
                  (vcu_rx_ids(ids, FZ_RX_COUNT + 2u) == FZ_RX_COUNT) && (vcu_rx_ids(ids, 2u) == 2u) &&
                  (vcu_calib_check(NULL) == VCU_ERR_ARG) && (vcu_calib_problem(NULL)[0] != '\0') &&
                  (vcu_sizeof_ctx() == sizeof(vcu_t)) && (vcu_sizeof_calib() == sizeof(vcu_calib_t)) &&
                  (vcu_calib_defaults() == &vcu_calib_default));
    if (ok == 0u) {
        violation(c, 11u, NULL, "a public function accepted arguments its contract refuses");
    }
}

void fz_run_ops(fz_ctx_t *c, const uint8_t *data, size_t size)
{
    reader_t r = {data, size, 0u};
    while ((r.i < r.n) && (c->m.tasks < FZ_TASK_BUDGET)) {
        const uint8_t op = u8(&r);
        if (op < 0xC0u) {
            op_frame(c, &r, op);
        } else if (op < 0xE0u) {
            for (uint32_t i = 0u; i <= (op & 0x1Fu); i++) {
                fz_task(c);
            }
        } else if (op < 0xF0u) {
            for (uint32_t i = 0u; i <= 4u * (op & 0x0Fu); i++) {
                hold_step(c);
            }
        } else if (op < 0xF7u) {
            fz_missed(c, u8(&r));
        } else if (op == 0xF7u) {
            fz_missed(c, u32le(&r));
        } else if (op < 0xFCu) {
            (void)fz_reset(c);
        } else if (op < 0xFFu) {
            /* plausible driving from a seed, between arbitrary frames */
            const uint32_t seed = u32le(&r);
            fz_generated_drive(c, seed, 1u + u8(&r));
        } else {
            api_misuse(c);
        }
    }
}

/* ---- generated drive (calibration harness, self-test) ----------------------------- */

static uint32_t rng_next(uint32_t *s)
{
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return x;
}

static uint32_t rng_below(uint32_t *s, uint32_t n)
{
    return rng_next(s) % n;
}

static void send_packed(fz_ctx_t *c, uint32_t k, uint8_t buf[8])
{
    const phsb_msg_info_t *info = &phsb_msgs[rx_msg[k]];
    uint8_t *p = payload_slot(c, info->dlc);
    memcpy(p, buf, info->dlc);
    const uint8_t ctr = c->m.seal_counter[k];
    c->m.seal_counter[k] = (uint8_t)((ctr + 1u) & 0x0Fu);
    seal(info->id, p, info->dlc, ctr);
    fz_frame(c, info->id, p, info->dlc, 0u);
}

static int16_t clamp16(int32_t x)
{
    return (int16_t)((x > 32767) ? 32767 : ((x < -32768) ? -32768 : x));
}

void fz_generated_drive(fz_ctx_t *c, uint32_t seed, uint32_t tasks)
{
    uint32_t s = (seed != 0u) ? seed : 0x9E3779B9u;
    int32_t v = (int32_t)rng_below(&s, 8000u); /* c01kmh */
    int32_t soc = 1500 + (int32_t)rng_below(&s, 8000u);
    int32_t eng = 800 + (int32_t)rng_below(&s, 1300u);
    uint16_t acc = 300u, brk = 0u;
    uint16_t tm_lim = 13000u, isg_lim = 6000u, dis = 2000u, chg = 1500u;
    uint8_t back = 0u;
    int32_t eng_off = 0; /* engine speed off the shaft's with the clutch closed */
    for (uint32_t t = 0u; (t < tasks) && (c->m.tasks < FZ_TASK_BUDGET); t++) {
        if ((t >= 5u) && ((t % 20u) == 0u)) { /* the first five steps keep the pedal down */
            const uint32_t what = rng_below(&s, 16u);
            acc = (what < 7u) ? (uint16_t)rng_below(&s, 1001u) : 0u;
            brk = ((what >= 7u) && (what < 13u)) ? (uint16_t)rng_below(&s, 1001u) : 0u;
            if (what == 13u) {
                acc = (uint16_t)(1001u + rng_below(&s, 23u)); /* out of range */
            } else if (what == 14u) {
                acc = (uint16_t)(100u + rng_below(&s, 900u)); /* both pedals */
                brk = (uint16_t)(100u + rng_below(&s, 900u));
            }
            tm_lim = (uint16_t)rng_below(&s, 30001u);
            isg_lim = (uint16_t)rng_below(&s, 30001u);
            dis = (uint16_t)rng_below(&s, 3001u);
            chg = (uint16_t)rng_below(&s, 3001u);
            back = (uint8_t)(rng_below(&s, 8u) == 0u);
            eng_off = (rng_below(&s, 8u) == 0u) ? 200 + (int32_t)rng_below(&s, 600u) : 0;
        }
        v += ((int32_t)acc - (int32_t)brk) / 40 - 2 + (int32_t)rng_below(&s, 5u);
        v = (v < 0) ? 0 : ((v > 12000) ? 12000 : v);
        soc += (int32_t)rng_below(&s, 5u) - 2 + ((rng_below(&s, 128u) == 0u) ? 900 : 0);
        soc = (soc < 0) ? 0 : ((soc > 10000) ? 10000 : soc);
        const int32_t shaft = (back != 0u) ? -(v * 30470 / 100000) / 4 : v * 30470 / 100000;
        eng += (int32_t)rng_below(&s, 201u) - 100;
        eng = (eng < 0) ? 0 : ((eng > 2600) ? 2600 : eng);
        const vcu_outputs_t *last = &c->v.last_out;
        uint8_t buf[8];
        const uint32_t drop = rng_below(&s, 64u); /* now and then one message is missing */
        if (drop != K_PEDAL) {
            const phsb_drv_pedal_t x = {acc, brk, (uint8_t)(rng_below(&s, 256u) == 0u), 0u, 0u};
            phsb_drv_pedal_pack(buf, &x);
            send_packed(c, K_PEDAL, buf);
        }
        if (drop != K_SPEED) {
            const phsb_chs_speed_t x = {(uint16_t)v, 0u, 0u};
            phsb_chs_speed_pack(buf, &x);
            send_packed(c, K_SPEED, buf);
        }
        if (drop != K_TM) {
            const phsb_tmc_status_t x = {(int16_t)shaft,
                                         clamp16(last->tm_trq_dNm + (int32_t)rng_below(&s, 101u) - 50),
                                         (uint8_t)(rng_below(&s, 512u) == 0u), 0u, 0u};
            phsb_tmc_status_pack(buf, &x);
            send_packed(c, K_TM, buf);
        }
        if (drop != K_TM_LIM) {
            const phsb_tmc_limits_t x = {tm_lim, tm_lim, 0u, 0u};
            phsb_tmc_limits_pack(buf, &x);
            send_packed(c, K_TM_LIM, buf);
        }
        const int32_t e = (last->clutch_closed != 0u) ? shaft + eng_off : eng;
        if (drop != K_ISG) {
            const phsb_isg_status_t x = {(int16_t)e, last->isg_trq_dNm, 0u, 0u, 0u};
            phsb_isg_status_pack(buf, &x);
            send_packed(c, K_ISG, buf);
        }
        if (drop != K_ISG_LIM) {
            const phsb_isg_limits_t x = {isg_lim, isg_lim, 0u, 0u};
            phsb_isg_limits_pack(buf, &x);
            send_packed(c, K_ISG_LIM, buf);
        }
        if (drop != K_ENG) {
            const phsb_ecu_status_t x = {(uint16_t)((e < 0) ? 0 : e), last->eng_trq_dNm,
                                         (uint8_t)(last->eng_trq_dNm > 0), 0u, 0u};
            phsb_ecu_status_pack(buf, &x);
            send_packed(c, K_ENG, buf);
        }
        if (drop != K_BMS) {
            const phsb_bms_status_t x = {(uint16_t)soc, 6000u, 0, 0u, 0u};
            phsb_bms_status_pack(buf, &x);
            send_packed(c, K_BMS, buf);
        }
        if (drop != K_BMS_LIM) {
            const phsb_bms_limits_t x = {dis, chg, 0u, 0u};
            phsb_bms_limits_pack(buf, &x);
            send_packed(c, K_BMS_LIM, buf);
        }
        fz_task(c);
    }
}
