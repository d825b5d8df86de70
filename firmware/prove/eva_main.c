/* The entry point of `make prove`'s EVA analysis (Frama-C; docs/safety.md, "Proven").
 *
 * Every public function of the core, called in any order, any number of times, with
 * any arguments a port or a binding can pass: any calibration (also ones the check
 * refuses), any frame (identifier, length, payload), any signal-level inputs, any
 * count of missed ticks, a reset (vcu_init) at any point. The loop runs an unknown
 * number of times and each pass picks an unknown call, so EVA's fixpoint covers every
 * sequence of calls; state carries over between them as it does on a target. EVA
 * reports every operation that could fail at run time (out-of-bounds access, division
 * by zero, signed overflow, invalid shift, uninitialised read...) for any of them.
 *
 * Pointers are always valid and sized as the API documents (a NULL or short buffer
 * is the caller's bug; NULL is refused by each function and tested in
 * tests/test_core_branches.py). `make prove` also checks that this file calls every
 * function the core defines: a new one must be added here.
 *
 * Only Frama-C compiles this file (its builtins give the unknown values).
 */
#include <stddef.h>

#include "__fc_builtin.h"
#include "gen/phsb_can.h"
#include "vcu_core.h"
#include "vcu_e2e.h"
#include "vcu_rules.h"
#include "vcu_safety.h"

static vcu_t ctx;
static vcu_safety_t layer;

static void any_bytes(void *p, size_t n)
{
    Frama_C_make_unknown((char *)p, n);
}

static uint32_t any_u32(uint32_t lo, uint32_t hi)
{
    return Frama_C_unsigned_int_interval(lo, hi);
}

static uint8_t any_u8(void)
{
    return (uint8_t)any_u32(0u, 255u);
}

static int32_t any_i32(void)
{
    return Frama_C_int_interval(INT32_MIN, INT32_MAX);
}

/* The frame-level and signal-level API on the one context. */
static void context_call(const vcu_calib_t *cal)
{
    uint8_t data[UINT8_MAX]; /* room for any length a port may pass (a raw DLC, a CAN FD length) */
    vcu_frame_t frames[VCU_TX_QUEUE_LEN + 2u];
    vcu_inputs_t in;
    vcu_outputs_t out;
    vcu_rx_stats_t st;
    uint32_t hits[VCU_SAFETY_RULES + 1u];
    switch (any_u32(0u, 9u)) {
    case 0u:
        any_bytes(data, sizeof data);
        (void)vcu_rx_frame(&ctx, any_u32(0u, UINT32_MAX), data, any_u8());
        break;
    case 1u:
        (void)vcu_task_10ms(&ctx);
        break;
    case 2u:
        (void)vcu_tx_pop(&ctx, &frames[0]);
        break;
    case 3u:
        any_bytes(&in, sizeof in);
        (void)vcu_step(&ctx, &in, &out);
        break;
    case 4u:
        (void)vcu_tick_missed(&ctx, any_u32(0u, UINT32_MAX));
        break;
    case 5u:
        any_bytes(frames, sizeof frames);
        (void)vcu_rx_frames(&ctx, frames, any_u32(0u, VCU_TX_QUEUE_LEN + 2u));
        break;
    case 6u:
        (void)vcu_tx_frames(&ctx, frames, any_u32(0u, VCU_TX_QUEUE_LEN + 2u));
        break;
    case 7u:
        (void)vcu_init(&ctx, (any_u32(0u, 1u) != 0u) ? cal : NULL); /* a reset mid-drive */
        break;
    case 8u:
        (void)vcu_rx_stats(&ctx, &st);
        (void)vcu_last_outputs(&ctx, &out);
        break;
    default:
        (void)vcu_safety_hits(&ctx, hits, any_u32(0u, VCU_SAFETY_RULES + 1u));
        break;
    }
}

/* The rule functions and the safety layer's hooks on their own (vcu_rules.h,
 * vcu_safety.h: the tests and the fuzzers call them so), with their own state. */
static void rule_call(const vcu_calib_t *cal)
{
    vcu_inputs_t in;
    vcu_outputs_t cmd;
    vcu_split_in_t sin;
    vcu_split_t sout;
    uint32_t faults = 0u;
    any_bytes(&in, sizeof in);
    switch (any_u32(0u, 6u)) {
    case 0u:
        (void)vcu_safety_rx(&layer, cal, &in, &faults);
        break;
    case 1u:
        any_bytes(&cmd, sizeof cmd);
        (void)vcu_safety_rules_hold(&layer, cal, &in, &cmd);
        vcu_safety_tx(&layer, cal, &in, &cmd);
        break;
    case 2u:
        vcu_safety_init(&layer);
        (void)vcu_regen_delivered_dNm(&in, any_u8());
        break;
    case 3u:
        (void)vcu_energy_initial((uint16_t)any_u32(0u, UINT16_MAX), cal);
        (void)vcu_energy_next(any_u8(), (uint16_t)any_u32(0u, UINT16_MAX), any_u8(), cal);
        break;
    case 4u:
        (void)vcu_clutch_next(any_u8(), any_u8(), (uint16_t)any_u32(0u, UINT16_MAX), any_i32(), any_u8(),
                              cal);
        (void)vcu_demand_dNm((uint16_t)any_u32(0u, UINT16_MAX), (uint16_t)any_u32(0u, UINT16_MAX), any_i32(),
                             cal);
        break;
    case 5u:
        any_bytes(&sin, sizeof sin);
        vcu_split(&sin, cal, &sout);
        break;
    default:
        (void)vcu_calib_problem(cal);
        (void)vcu_calib_problem(NULL);
        (void)vcu_calib_defaults();
        break;
    }
}

/* The generated codec (gen/phsb_can.c): every message both ways, and the E2E helpers. */
#define CODEC(name)                                                                                          \
    do {                                                                                                     \
        phsb_##name##_t m;                                                                                   \
        any_bytes(&m, sizeof m);                                                                             \
        phsb_##name##_pack(buf, &m);                                                                         \
        any_bytes(buf, sizeof buf);                                                                          \
        phsb_##name##_unpack(&m, buf);                                                                       \
    } while (0)

static void codec_call(void)
{
    uint8_t buf[8];
    uint16_t ids[PHSB_MSG_COUNT + 1u];
    CODEC(rig_sync);
    CODEC(vcu_ptcmd);
    CODEC(vcu_auxcmd);
    CODEC(drv_pedal);
    CODEC(chs_speed);
    CODEC(tmc_status);
    CODEC(tmc_limits);
    CODEC(isg_status);
    CODEC(isg_limits);
    CODEC(ecu_status);
    CODEC(bms_status);
    CODEC(bms_limits);
    CODEC(vcu_status);
    CODEC(vcu_diag);
    any_bytes(buf, sizeof buf);
    const uint8_t dlc = (uint8_t)any_u32(2u, 8u); /* the E2E contracts: vcu_e2e.h */
    const uint32_t id = any_u32(0u, UINT32_MAX);
    (void)vcu_e2e_checksum(id, buf, dlc);
    (void)vcu_e2e_counter(buf, dlc);
    vcu_e2e_seal(id, buf, dlc, any_u8());
    (void)phsb_msg_find(id);
    (void)vcu_rx_ids(ids, any_u32(0u, PHSB_MSG_COUNT + 1u));
    (void)vcu_sizeof_ctx();
    (void)vcu_sizeof_inputs();
    (void)vcu_sizeof_outputs();
    (void)vcu_sizeof_calib();
    (void)vcu_sizeof_safety();
}

int main(void)
{
    vcu_calib_t cal;
    any_bytes(&cal, sizeof cal);
    (void)vcu_init(&ctx, &cal);
    vcu_safety_init(&layer);
    while (any_u32(0u, 1u) != 0u) {
        if (any_u32(0u, 1u) != 0u) {
            any_bytes(&cal, sizeof cal); /* the caller's struct changes: the core must not care */
        }
        switch (any_u32(0u, 2u)) {
        case 0u:
            context_call(&cal);
            break;
        case 1u:
            rule_call(&cal);
            break;
        default:
            codec_call();
            break;
        }
    }
    return 0;
}
