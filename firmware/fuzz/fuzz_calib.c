/* libFuzzer harness (b): the calibration check. The input's first byte picks how the
 * next sizeof(vcu_calib_t) bytes become a calibration: even, XORed onto the default
 * (an all-zero input is the default, and small mutations stay near it, where most
 * calibrations pass the check); odd, taken as they are. vcu_init must refuse a bad
 * calibration cleanly (and every later call with VCU_ERR_STATE); an accepted one runs
 * the rest of the input as operations, then a generated drive, under the rule checks. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_vcu.h"

#define GENERATED_TASKS 120u

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static uint32_t fnv1a(const uint8_t *p, size_t n)
{
    uint32_t h = 2166136261u;
    for (size_t i = 0u; i < n; i++) {
        h = (h ^ p[i]) * 16777619u;
    }
    return h;
}

static void refused_everywhere(fz_ctx_t *c)
{
    static const uint8_t frame[8] = {0};
    vcu_outputs_t out;
    vcu_frame_t f = {0};
    vcu_rx_stats_t st;
    uint32_t hits[VCU_SAFETY_RULES];
    if ((vcu_task_10ms(&c->v) != VCU_ERR_STATE) || (vcu_tick_missed(&c->v, 1u) != VCU_ERR_STATE) ||
        (vcu_rx_frame(&c->v, 0x110u, frame, 5u) != VCU_ERR_STATE) ||
        (vcu_rx_frames(&c->v, &f, 0u) != VCU_ERR_STATE) ||
        (vcu_step(&c->v, &c->v.rx_in, &out) != VCU_ERR_STATE) || (vcu_tx_pop(&c->v, &f) != VCU_ERR_STATE) ||
        (vcu_tx_frames(&c->v, &f, 1u) != VCU_ERR_STATE) || (vcu_rx_stats(&c->v, &st) != VCU_ERR_STATE) ||
        (vcu_last_outputs(&c->v, &out) != VCU_ERR_STATE) ||
        (vcu_safety_hits(&c->v, hits, VCU_SAFETY_RULES) != VCU_ERR_STATE)) {
        fprintf(stderr, "fuzz_calib: VIOLATION API contract: a refused calibration left a usable context\n");
        abort();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static fz_ctx_t c;
    vcu_calib_t cal = vcu_calib_default;
    uint8_t raw[sizeof(vcu_calib_t)] = {0};
    const size_t n = (size > 1u) ? (((size - 1u) < sizeof raw) ? (size - 1u) : sizeof raw) : 0u;
    if (n > 0u) {
        memcpy(raw, data + 1, n);
    }
    if ((size > 0u) && ((data[0] & 1u) != 0u)) {
        memcpy(&cal, raw, sizeof cal);
    } else {
        uint8_t *b = (uint8_t *)&cal;
        for (size_t i = 0u; i < sizeof cal; i++) {
            b[i] = (uint8_t)(b[i] ^ raw[i]);
        }
    }
    fz_ctx_open(&c, &cal);
    const int32_t rc = fz_reset(&c);
    const char *problem = vcu_calib_problem(&c.cal);
    if ((rc != VCU_OK) != (problem[0] != '\0')) {
        fprintf(stderr, "fuzz_calib: VIOLATION API contract: vcu_init %d but vcu_calib_problem \"%s\"\n",
                (int)rc, problem);
        abort();
    }
    if (rc != VCU_OK) {
        if (rc != VCU_ERR_CALIB) {
            fprintf(stderr, "fuzz_calib: VIOLATION API contract: vcu_init returned %d\n", (int)rc);
            abort();
        }
        refused_everywhere(&c);
    } else {
        const size_t used = (size > 0u) ? 1u + n : 0u;
        fz_run_ops(&c, data + used, size - used);
        fz_generated_drive(&c, fnv1a(data, size), GENERATED_TASKS);
    }
    fz_ctx_close(&c);
    return 0;
}
