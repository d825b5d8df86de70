/* Test-only accessors, compiled into libvcu.so (the Python binding's library) and
 * nowhere else: not into libvcu_core.a, the ports or the MCU image
 * (firmware/CMakeLists.txt). In the manner of panda's libsafety test helpers, they
 * reach what the public API cannot: the core's static inline fixed-point helpers
 * (vcu_fxp.h) and counters that saturate only after 2^32 events.
 */
#ifndef VCU_TEST_API_H
#define VCU_TEST_API_H

#include <stdint.h>

#include "vcu_core.h"

/* The helpers of vcu_fxp.h, one wrapper each. */
int32_t vcu_test_fxp_abs(int32_t x);
int32_t vcu_test_fxp_sat_i64(int64_t x);
int32_t vcu_test_fxp_add_sat(int32_t a, int32_t b);
int32_t vcu_test_fxp_sub_sat(int32_t a, int32_t b);
int32_t vcu_test_fxp_neg_sat(int32_t x);
int32_t vcu_test_fxp_muldiv(int32_t x, int32_t num, int32_t den);
int32_t vcu_test_fxp_power_W(int32_t trq_dNm, int32_t spd_rpm);
int32_t vcu_test_fxp_trq_from_power_dNm(int32_t pwr_W, int32_t spd_rpm);
/* A table of n points (x, y), read at xq. */
int32_t vcu_test_fxp_lut(const int16_t *x, const int16_t *y, uint8_t n, int32_t xq);

/* Presets every free-running counter of an initialised context (the three receive
 * counters and the safety layer's hits per rule) to value, e.g. UINT32_MAX - 1. */
void vcu_test_set_counters(vcu_t *v, uint32_t value);

/* The per-rule hit counts of a bare safety layer state (vcu_safety_hits reads those of
 * a context); returns how many were written (at most n). */
uint32_t vcu_test_safety_hits(const vcu_safety_t *s, uint32_t *hits, uint32_t n);

/* Sizes of the split's internal structures (vcu_rules.h), for a binding's mirror. */
uint32_t vcu_test_sizeof_split_in(void);
uint32_t vcu_test_sizeof_split_out(void);

#endif /* VCU_TEST_API_H */
