/* Frame level: table-driven receive checks, decoding, timeouts, and transmission. */
#include <stddef.h>

#include "vcu_core.h"
#include "vcu_e2e.h"
#include "vcu_fxp.h"

/* Which input source each received message feeds (0: not an input of the VCU). */
static const uint16_t rx_source[PHSB_MSG_COUNT] = {
    [PHSB_MSG_DRV_PEDAL] = VCU_SRC_PEDAL,    [PHSB_MSG_CHS_SPEED] = VCU_SRC_SPEED,
    [PHSB_MSG_TMC_STATUS] = VCU_SRC_TM,      [PHSB_MSG_TMC_LIMITS] = VCU_SRC_TM_LIM,
    [PHSB_MSG_ISG_STATUS] = VCU_SRC_ISG,     [PHSB_MSG_ISG_LIMITS] = VCU_SRC_ISG_LIM,
    [PHSB_MSG_ECU_STATUS] = VCU_SRC_ENG,     [PHSB_MSG_BMS_STATUS] = VCU_SRC_BMS,
    [PHSB_MSG_BMS_LIMITS] = VCU_SRC_BMS_LIM,
};

static uint32_t sat_inc_u32(uint32_t x)
{
    return (x < UINT32_MAX) ? (x + 1u) : x;
}

/* Decode into the input image. A component reporting a fault counts as lost. Called
 * only for the messages rx_source admits, each with its case: the default stays for
 * MISRA (16.4) and cannot be taken, so its branch is excluded from the coverage figure
 * (docs/safety.md, "Coverage exclusions"). */
static uint8_t decode(vcu_t *v, int32_t idx, const uint8_t buf[8])
{
    vcu_inputs_t *in = &v->rx_in;
    switch (idx) { /* GCOVR_EXCL_BR_LINE: default unreachable behind rx_source */
    case PHSB_MSG_DRV_PEDAL: {
        phsb_drv_pedal_t m;
        phsb_drv_pedal_unpack(&m, buf);
        in->acc_pedal_pml = m.acc_pedal_pml;
        in->brk_pedal_pml = m.brk_pedal_pml;
        in->charge_event = m.charge_event;
        return 1u;
    }
    case PHSB_MSG_CHS_SPEED: {
        phsb_chs_speed_t m;
        phsb_chs_speed_unpack(&m, buf);
        in->veh_spd_c01kmh = m.veh_spd_c01kmh;
        return 1u;
    }
    case PHSB_MSG_TMC_STATUS: {
        phsb_tmc_status_t m;
        phsb_tmc_status_unpack(&m, buf);
        in->tm_spd_rpm = m.tm_spd_rpm;
        in->tm_trq_act_dNm = m.tm_trq_act_dNm;
        return (uint8_t)(m.tm_fault == 0u);
    }
    case PHSB_MSG_TMC_LIMITS: {
        phsb_tmc_limits_t m;
        phsb_tmc_limits_unpack(&m, buf);
        in->tm_trq_mot_max_dNm = m.tm_trq_mot_max_dNm;
        in->tm_trq_gen_max_dNm = m.tm_trq_gen_max_dNm;
        return 1u;
    }
    case PHSB_MSG_ISG_STATUS: {
        phsb_isg_status_t m;
        phsb_isg_status_unpack(&m, buf);
        in->isg_trq_act_dNm = m.isg_trq_act_dNm;
        return (uint8_t)(m.isg_fault == 0u);
    }
    case PHSB_MSG_ISG_LIMITS: {
        phsb_isg_limits_t m;
        phsb_isg_limits_unpack(&m, buf);
        in->isg_trq_mot_max_dNm = m.isg_trq_mot_max_dNm;
        in->isg_trq_gen_max_dNm = m.isg_trq_gen_max_dNm;
        return 1u;
    }
    case PHSB_MSG_ECU_STATUS: {
        phsb_ecu_status_t m;
        phsb_ecu_status_unpack(&m, buf);
        in->eng_spd_rpm = (int16_t)vcu_min_i32(m.eng_spd_rpm, INT16_MAX);
        in->eng_trq_act_dNm = m.eng_trq_act_dNm;
        return 1u;
    }
    case PHSB_MSG_BMS_STATUS: {
        phsb_bms_status_t m;
        phsb_bms_status_unpack(&m, buf);
        in->soc_c01pct = m.soc_c01pct;
        return 1u;
    }
    case PHSB_MSG_BMS_LIMITS: {
        phsb_bms_limits_t m;
        phsb_bms_limits_unpack(&m, buf);
        in->p_dis_max_hW = m.p_dis_max_hW;
        in->p_chg_max_hW = m.p_chg_max_hW;
        return 1u;
    }
    default:
        return 0u;
    }
}

static uint32_t timeout_ms(const vcu_t *v, uint32_t idx)
{
    return (uint32_t)phsb_msgs[idx].cycle_ms * v->cal.rx_timeout_cycles;
}

/* An alive counter's step from the last accepted frame (modulo 16). */
typedef enum {
    E2E_IN_SEQUENCE, /* 1 .. max_step: the next frame, or up to max_step - 1 lost */
    E2E_STALE,       /* 0 (repeated) or more than 8 (behind: older than the last) */
    E2E_AHEAD        /* max_step + 1 .. 8: the counter jumped forward */
} e2e_seq_t;

static e2e_seq_t e2e_classify(uint8_t step, uint8_t max_step)
{
    e2e_seq_t seq = E2E_STALE;
    if ((step >= 1u) && (step <= max_step)) {
        seq = E2E_IN_SEQUENCE;
    } else if ((step > max_step) && (step <= 8u)) {
        seq = E2E_AHEAD;
    } else {
        /* repeated or behind */
    }
    return seq;
}

/* In-sequence frames needed after a jump before the source counts again. A stuck
 * sender replaying a loop of L frames (5, 6, 5, 6...) steps out of sequence once per
 * turn unless the loop looks in sequence (L >= 17 - max_step); a loop stepping behind
 * is stale and never re-synchronises, one jumping ahead (L >= 9) brings L - 1 frames in
 * sequence per turn. Waiting for 16 - max_step of them rejects every loop the counter
 * can reveal; longer loops look like lost frames to any 4-bit counter. */
static uint8_t e2e_resync_frames(uint8_t max_step)
{
    return (uint8_t)(16u - max_step);
}

int32_t vcu_rx_frame(vcu_t *v, uint32_t id, const uint8_t *data, uint8_t dlc)
{
    if (v == NULL) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    const int32_t idx = phsb_msg_find(id);
    if ((idx < 0) || (rx_source[idx] == 0u)) {
        v->rx_unknown_frames = sat_inc_u32(v->rx_unknown_frames);
        return VCU_ERR_REJECTED;
    }
    const phsb_msg_info_t *info = &phsb_msgs[idx];
    if ((data == NULL) || (dlc != info->dlc)) {
        v->rx_bad_length_frames = sat_inc_u32(v->rx_bad_length_frames);
        return VCU_ERR_REJECTED;
    }
    uint8_t buf[8] = {0};
    for (uint32_t i = 0u; i < dlc; i++) {
        buf[i] = data[i];
    }
    vcu_rx_slot_t *slot = &v->rx[idx];
    /* Every message the VCU receives carries the alive counter and checksum (a test
     * checks the DBC), so the other branch cannot be taken. It stays: checking such a
     * message anyway would judge bytes that are no counter or checksum (and read
     * outside a one-byte frame). Excluded from the coverage figure (docs/safety.md,
     * "Coverage exclusions"). */
    if (info->e2e != 0u) { /* GCOVR_EXCL_BR_LINE: every input is E2E-protected */
        const uint8_t counter = vcu_e2e_counter(buf, dlc);
        const uint8_t step = (uint8_t)((counter - slot->last_counter) & 0x0Fu);
        /* A sender silent for longer than the timeout (from vcu_init on, too) starts a
         * new sequence: its counter moved on while nothing arrived. Its first authentic
         * frame is only the reference; the source counts from the next one in sequence,
         * so a frozen sender repeating one frame slower than the timeout never does. */
        const uint8_t restart = (uint8_t)(slot->quiet_ms > timeout_ms(v, (uint32_t)idx));
        const uint8_t checksum_ok = (uint8_t)(buf[dlc - 1u] == vcu_e2e_checksum(id, buf, dlc));
        if ((checksum_ok != 0u) && (restart != 0u)) {
            slot->quiet_ms = 0u;
            slot->last_counter = counter;
            slot->seq_wait = 1u;
            return VCU_ERR_REJECTED; /* authentic, not yet trusted */
        }
        if (checksum_ok != 0u) {
            slot->quiet_ms = 0u;
        }
        const e2e_seq_t seq = e2e_classify(step, v->cal.e2e_max_counter_step);
        if ((checksum_ok == 0u) || (seq != E2E_IN_SEQUENCE)) {
            v->rx_bad_e2e_frames = sat_inc_u32(v->rx_bad_e2e_frames);
            if (slot->bad_run < UINT8_MAX) {
                slot->bad_run++;
            }
            /* An authentic frame ahead of the sequence (a sender reset, a lost burst)
             * re-synchronises the counter, and the source counts again only after a
             * run in sequence. A frame with a bad checksum is foreign, a repeated or
             * older one stale: neither changes the sequence. */
            if ((checksum_ok != 0u) && (seq == E2E_AHEAD)) {
                slot->last_counter = counter;
                slot->seq_wait = e2e_resync_frames(v->cal.e2e_max_counter_step);
            }
            return VCU_ERR_REJECTED;
        }
        slot->last_counter = counter;
        if (slot->seq_wait > 0u) {
            slot->seq_wait--;
            if (slot->seq_wait > 0u) {
                return VCU_ERR_REJECTED; /* authentic and in sequence, not yet trusted */
            }
        }
    }
    /* A frame whose content says "faulted" still refreshes timing; it is just not valid. */
    slot->bad_run = (decode(v, idx, buf) != 0u) ? 0u : UINT8_MAX;
    slot->age_ms = 0u;
    slot->seen = 1u;
    return VCU_OK;
}

static uint16_t rx_valid_mask(const vcu_t *v)
{
    uint16_t valid = 0u;
    for (uint32_t i = 0u; i < (uint32_t)PHSB_MSG_COUNT; i++) {
        const vcu_rx_slot_t *slot = &v->rx[i];
        if ((rx_source[i] != 0u) && (slot->seen != 0u) && (slot->age_ms <= timeout_ms(v, i)) &&
            (slot->bad_run < v->cal.e2e_fault_frames)) {
            valid |= rx_source[i];
        }
    }
    return valid;
}

/* The frames one task sends, each in a fixed slot of the queue: the two commands every
 * task, status and diagnostics every VCU_Status cycle. The slots are constant indices
 * and the queue is checked here, at compile time, to hold them all: no run-time guard
 * is needed. */
#define TX_SLOT_PTCMD  0u
#define TX_SLOT_AUXCMD 1u
#define TX_SLOT_STATUS 2u
#define TX_SLOT_DIAG   3u
#define TX_SLOTS       4u
#if VCU_TX_QUEUE_LEN < TX_SLOTS
#error "VCU_TX_QUEUE_LEN must hold every frame one task sends (TX_SLOTS)"
#endif

static void tx_put(vcu_t *v, vcu_frame_t *f, uint32_t idx, const uint8_t buf[8])
{
    f->id = phsb_msgs[idx].id;
    f->dlc = phsb_msgs[idx].dlc;
    for (uint32_t i = 0u; i < 8u; i++) {
        f->data[i] = buf[i];
    }
    if (phsb_msgs[idx].e2e != 0u) {
        vcu_e2e_seal(f->id, f->data, f->dlc, v->tx_counter[idx]);
        v->tx_counter[idx] = (uint8_t)((v->tx_counter[idx] + 1u) & 0x0Fu);
    }
}

static uint16_t sat_u16_u32(uint32_t x)
{
    return (x > UINT16_MAX) ? UINT16_MAX : (uint16_t)x;
}

static void tx_build(vcu_t *v, const vcu_outputs_t *out)
{
    uint8_t buf[8];
    const phsb_vcu_ptcmd_t pt = {
        .tm_trq_req_dNm = out->tm_trq_dNm,
        .isg_trq_req_dNm = out->isg_trq_dNm,
        .eng_trq_req_dNm = out->eng_trq_dNm,
        .eng_on_req = out->eng_on,
        .clutch_req = out->clutch_closed,
    };
    phsb_vcu_ptcmd_pack(buf, &pt);
    tx_put(v, &v->tx[TX_SLOT_PTCMD], PHSB_MSG_VCU_PTCMD, buf);
    const phsb_vcu_auxcmd_t aux = {
        .brk_fric_req_daNm = out->brk_fric_daNm,
        .eng_spd_req_rpm = out->eng_spd_req_rpm,
        .energy_mode = out->energy_mode,
        .work_mode = out->work_mode,
        .series_sub = out->series_sub,
    };
    phsb_vcu_auxcmd_pack(buf, &aux);
    tx_put(v, &v->tx[TX_SLOT_AUXCMD], PHSB_MSG_VCU_AUXCMD, buf);
    v->tx_len = (uint8_t)(TX_SLOT_AUXCMD + 1u);
    if (v->status_phase_ms == 0u) {
        const phsb_vcu_status_t st = {
            .soc_used_c01pct = out->soc_used_c01pct,
            .fault_flags = out->fault_flags,
            .td_Nm = vcu_sat_i16(out->td_dNm / 10),
        };
        phsb_vcu_status_pack(buf, &st);
        tx_put(v, &v->tx[TX_SLOT_STATUS], PHSB_MSG_VCU_STATUS, buf);
        uint32_t hits = 0u;
        for (uint32_t i = 0u; i < VCU_SAFETY_RULES; i++) {
            hits += v->safety.hits[i] & 0xFFFFu; /* modulo 2^16 below: no overflow */
        }
        /* Free-running counters, sent modulo 2^16: a receiver takes differences. */
        const phsb_vcu_diag_t dg = {
            .rx_unknown_frames = (uint16_t)(v->rx_unknown_frames & 0xFFFFu),
            .rx_bad_length_frames = (uint16_t)(v->rx_bad_length_frames & 0xFFFFu),
            .rx_bad_e2e_frames = (uint16_t)(v->rx_bad_e2e_frames & 0xFFFFu),
            .safety_clamps = (uint16_t)(hits & 0xFFFFu),
        };
        phsb_vcu_diag_pack(buf, &dg);
        tx_put(v, &v->tx[TX_SLOT_DIAG], PHSB_MSG_VCU_DIAG, buf);
        v->tx_len = (uint8_t)(TX_SLOT_DIAG + 1u);
    }
}

/* The status schedule's phase, kept modulo its cycle: a free-running millisecond count
 * wraps after 49.7 days at a value no multiple of 100, and status would never go out
 * again. */
static void advance_status_phase(vcu_t *v, uint32_t ms)
{
    v->status_phase_ms = (v->status_phase_ms + (ms % PHSB_VCU_STATUS_CYCLE_MS)) % PHSB_VCU_STATUS_CYCLE_MS;
}

/* The ages run on time, missed periods included. The senders' silences run on the
 * tasks that ran (quiet_ms, aged by vcu_task_10ms alone): the frames queued during an
 * overrun are read after vcu_tick_missed, and a sender that went on sending through it
 * was not silent (a stuck one would otherwise get a reference and a stale frame taken
 * after each overrun: third outside review). */
static void age_slots(vcu_t *v, uint32_t ms, uint8_t task_ran)
{
    for (uint32_t i = 0u; i < (uint32_t)PHSB_MSG_COUNT; i++) {
        v->rx[i].age_ms = sat_u16_u32((uint32_t)v->rx[i].age_ms + ms);
        if (task_ran != 0u) {
            v->rx[i].quiet_ms = sat_u16_u32((uint32_t)v->rx[i].quiet_ms + ms);
        }
    }
}

int32_t vcu_task_10ms(vcu_t *v)
{
    if (v == NULL) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    age_slots(v, VCU_STEP_MS, 1u);
    vcu_inputs_t in = v->rx_in;
    in.valid = rx_valid_mask(v);
    vcu_outputs_t out;
    (void)vcu_step(v, &in, &out); /* cannot fail: arguments checked above */
    v->tx_next = 0u;
    tx_build(v, &out); /* sets tx_len */
    advance_status_phase(v, VCU_STEP_MS);
    return VCU_OK;
}

int32_t vcu_tick_missed(vcu_t *v, uint32_t periods)
{
    if (v == NULL) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    /* Ages saturate at 65.535 s, far beyond any timeout: clamp the product first. */
    const uint32_t ms = ((periods < 6554u) ? periods : 6554u) * VCU_STEP_MS;
    age_slots(v, ms, 0u);
    advance_status_phase(v, ms);
    return VCU_OK;
}

int32_t vcu_tx_pop(vcu_t *v, vcu_frame_t *frame)
{
    if ((v == NULL) || (frame == NULL)) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    if (v->tx_next >= v->tx_len) {
        return 0;
    }
    *frame = v->tx[v->tx_next];
    v->tx_next++;
    return 1;
}

int32_t vcu_rx_frames(vcu_t *v, const vcu_frame_t *frames, uint32_t n)
{
    if ((v == NULL) || ((frames == NULL) && (n > 0u))) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    int32_t accepted = 0;
    for (uint32_t i = 0u; i < n; i++) {
        if ((vcu_rx_frame(v, frames[i].id, frames[i].data, frames[i].dlc) == VCU_OK) &&
            (accepted < INT32_MAX)) {
            accepted++;
        }
    }
    return accepted;
}

int32_t vcu_tx_frames(vcu_t *v, vcu_frame_t *out, uint32_t max)
{
    if ((v == NULL) || (out == NULL)) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    uint32_t n = 0u;
    while ((n < max) && (vcu_tx_pop(v, &out[n]) == 1)) {
        n++;
    }
    return (int32_t)n; /* at most VCU_TX_QUEUE_LEN */
}

uint32_t vcu_rx_ids(uint16_t *ids, uint32_t max)
{
    if (ids == NULL) {
        return 0u;
    }
    uint32_t n = 0u;
    for (uint32_t i = 0u; i < (uint32_t)PHSB_MSG_COUNT; i++) {
        if ((rx_source[i] != 0u) && (n < max)) {
            ids[n] = phsb_msgs[i].id;
            n++;
        }
    }
    return n;
}

int32_t vcu_rx_stats(const vcu_t *v, vcu_rx_stats_t *stats)
{
    if ((v == NULL) || (stats == NULL)) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    stats->unknown_id = v->rx_unknown_frames;
    stats->bad_length = v->rx_bad_length_frames;
    stats->bad_e2e = v->rx_bad_e2e_frames;
    return VCU_OK;
}

int32_t vcu_last_outputs(const vcu_t *v, vcu_outputs_t *out)
{
    if ((v == NULL) || (out == NULL)) {
        return VCU_ERR_ARG;
    }
    if (v->cal_ok == 0u) {
        return VCU_ERR_STATE;
    }
    *out = v->last_out;
    return VCU_OK;
}
