/* Test-only accessors (vcu_test_api.h): libvcu.so only. */
#include "vcu_test_api.h"

#include <stddef.h>

#include "vcu_fxp.h"
#include "vcu_rules.h"

int32_t vcu_test_fxp_abs(int32_t x)
{
    return vcu_abs_i32(x);
}

int32_t vcu_test_fxp_sat_i64(int64_t x)
{
    return vcu_sat_i64(x);
}

int32_t vcu_test_fxp_add_sat(int32_t a, int32_t b)
{
    return vcu_add_sat(a, b);
}

int32_t vcu_test_fxp_sub_sat(int32_t a, int32_t b)
{
    return vcu_sub_sat(a, b);
}

int32_t vcu_test_fxp_neg_sat(int32_t x)
{
    return vcu_neg_sat(x);
}

int32_t vcu_test_fxp_muldiv(int32_t x, int32_t num, int32_t den)
{
    return vcu_muldiv(x, num, den);
}

int32_t vcu_test_fxp_power_W(int32_t trq_dNm, int32_t spd_rpm)
{
    return vcu_power_W(trq_dNm, spd_rpm);
}

int32_t vcu_test_fxp_trq_from_power_dNm(int32_t pwr_W, int32_t spd_rpm)
{
    return vcu_trq_from_power_dNm(pwr_W, spd_rpm);
}

int32_t vcu_test_fxp_lut(const int16_t *x, const int16_t *y, uint8_t n, int32_t xq)
{
    const vcu_lut_t t = {x, y, n};
    return vcu_lut(&t, xq);
}

void vcu_test_set_counters(vcu_t *v, uint32_t value)
{
    v->rx_unknown_frames = value;
    v->rx_bad_length_frames = value;
    v->rx_bad_e2e_frames = value;
    for (uint32_t i = 0u; i < VCU_SAFETY_RULES; i++) {
        v->safety.hits[i] = value;
    }
}

uint32_t vcu_test_sizeof_split_in(void)
{
    return (uint32_t)sizeof(vcu_split_in_t);
}

uint32_t vcu_test_sizeof_split_out(void)
{
    return (uint32_t)sizeof(vcu_split_t);
}

uint32_t vcu_test_safety_hits(const vcu_safety_t *s, uint32_t *hits, uint32_t n)
{
    uint32_t i = 0u;
    if ((s != NULL) && (hits != NULL)) {
        while ((i < n) && (i < VCU_SAFETY_RULES)) {
            hits[i] = s->hits[i];
            i++;
        }
    }
    return i;
}
