/* Fixed-point helpers: saturation, clamping, table interpolation, power/torque.
 *
 * Units: torque in dNm (0.1 Nm), speed in rpm, power in W. All arithmetic that can
 * overflow goes through a wider type and saturates back; nothing here uses floating
 * point (the build checks the objects for soft-float helpers).
 */
#ifndef VCU_FXP_H
#define VCU_FXP_H

#include <stdint.h>

/* The ACSL contracts state what the safety layer's proofs (make prove, WP) use. */
/*@ assigns \nothing;
    ensures \result == (a < b ? a : b); */
static inline int32_t vcu_min_i32(int32_t a, int32_t b)
{
    return (a < b) ? a : b;
}
/*@ assigns \nothing;
    ensures \result == (a > b ? a : b); */
static inline int32_t vcu_max_i32(int32_t a, int32_t b)
{
    return (a > b) ? a : b;
}

/*@ assigns \nothing;
    ensures \result == (x < lo ? lo : (x > hi ? hi : x)); */
static inline int32_t vcu_clamp_i32(int32_t x, int32_t lo, int32_t hi)
{
    return (x < lo) ? lo : ((x > hi) ? hi : x);
}

/*@ assigns \nothing;
    ensures \result >= 0; */
static inline int32_t vcu_abs_i32(int32_t x)
{
    return (x < 0) ? ((x == INT32_MIN) ? INT32_MAX : -x) : x;
}

/*@ assigns \nothing; */
static inline int32_t vcu_sat_i64(int64_t x)
{
    return (x > INT32_MAX) ? INT32_MAX : ((x < INT32_MIN) ? INT32_MIN : (int32_t)x);
}

/*@ assigns \nothing;
    ensures \result == (x < INT16_MIN ? INT16_MIN : (x > INT16_MAX ? INT16_MAX : x)); */
static inline int16_t vcu_sat_i16(int32_t x)
{
    return (int16_t)vcu_clamp_i32(x, INT16_MIN, INT16_MAX);
}

/*@ assigns \nothing; */
static inline uint16_t vcu_sat_u16(int32_t x)
{
    return (uint16_t)vcu_clamp_i32(x, 0, UINT16_MAX);
}

/*@ assigns \nothing; */
static inline int32_t vcu_add_sat(int32_t a, int32_t b)
{
    return vcu_sat_i64((int64_t)a + b);
}
/*@ assigns \nothing; */
static inline int32_t vcu_sub_sat(int32_t a, int32_t b)
{
    return vcu_sat_i64((int64_t)a - b);
}

/*@ assigns \nothing; */
static inline int32_t vcu_neg_sat(int32_t x)
{
    return (x == INT32_MIN) ? INT32_MAX : -x;
}

/* x * num / den rounded toward zero, saturated; a zero den gives 0 (callers' inputs
 * are validated, so this is a guard, not a result). The product of two int32 fits
 * int64; the quotient is saturated. */
/*@ assigns \nothing; */
static inline int32_t vcu_muldiv(int32_t x, int32_t num, int32_t den)
{
    /* Frama-C EVA (make prove) keeps the signs of den apart, so that the guard below
     * visibly excludes 0 from the divisor. */
    /*@ split den < 0; */
    return (den == 0) ? 0 : vcu_sat_i64(((int64_t)x * num) / den);
}

/* Mechanical power P = T * w: W = dNm * rpm * (2 pi / 60) / 10. T * rpm fits int64
 * (at most 2^62); beyond +-2^40 the power saturates int32 anyway (2^31 W needs 2.1e11),
 * so the product is clamped there and the last factor keeps it in int64 (2^40 * 2^14). */
/*@ assigns \nothing; */
static inline int32_t vcu_power_W(int32_t trq_dNm, int32_t spd_rpm)
{
    const int64_t lim = INT64_C(1099511627776); /* 2^40 */
    const int64_t p = (int64_t)trq_dNm * spd_rpm;
    const int64_t p_clamped = (p > lim) ? lim : ((p < -lim) ? -lim : p);
    return vcu_sat_i64((p_clamped * 10472) / 1000000);
}

/* Torque for a power at a speed (dNm); zero at standstill, where no power flows.
 * |pwr_W| * 95493 < 2^31 * 2^17 fits int64. */
/*@ assigns \nothing; */
static inline int32_t vcu_trq_from_power_dNm(int32_t pwr_W, int32_t spd_rpm)
{
    return (spd_rpm == 0) ? 0 : vcu_sat_i64(((int64_t)pwr_W * 95493) / ((int64_t)spd_rpm * 1000));
}

/* A 1-D lookup table: x breakpoints strictly increasing; clamped at both ends. A
 * table with no points reads 0. The scan stops at the first breakpoint at or above x,
 * so the pair it interpolates between always brackets x (x0 < x <= x1, also when the
 * breakpoints are not increasing): nothing divides by zero or reads past the end. */
typedef struct {
    const int16_t *x;
    const int16_t *y;
    uint8_t n;
} vcu_lut_t;

/*@ assigns \nothing; */
static inline int32_t vcu_lut(const vcu_lut_t *t, int32_t x)
{
    if (t->n == 0u) {
        return 0;
    }
    if (x <= t->x[0]) {
        return t->y[0];
    }
    const uint32_t last = (uint32_t)t->n - 1u;
    if (x >= t->x[last]) {
        return t->y[last];
    }
    uint32_t i = 1u;
    /*@ loop assigns i; */
    while ((i < last) && (x > t->x[i])) { /* tables are short (<= 48 points): a scan is cheap */
        i++;
    }
    const int32_t x0 = t->x[i - 1u];
    const int32_t y0 = t->y[i - 1u];
    const int32_t dx = (int32_t)t->x[i] - x0;
    const int32_t dy = (int32_t)t->y[i] - y0;
    /* x > x0: the first test for i = 1, the scan's for i > 1; x <= x[i] where the scan
     * stopped, x < x[last] when it ran to the end. So 0 < x - x0 <= dx < 2^16 and
     * |dy| < 2^16: the quotient is within [y0, y1]. */
    return y0 + (int32_t)(((int64_t)dy * ((int64_t)x - x0)) / dx);
}

/* Fault debouncing, shared by the plausibility checks and the torque monitors: a
 * deviating sample adds VCU_DEBOUNCE_UP, an agreeing one takes 1, and the count stops
 * at VCU_DEBOUNCE_UP * limit_steps, where the fault stands. A constant deviation stands
 * after limit_steps samples, and one present in more than 1 sample of
 * VCU_DEBOUNCE_UP + 1 still accumulates (a count of +1 and -1 never saw one present
 * every other sample); leaving the cap takes VCU_DEBOUNCE_UP * limit_steps agreeing
 * samples. */
#define VCU_DEBOUNCE_UP 3u

/*@ assigns \nothing; */
static inline uint8_t vcu_debounce_cap(uint8_t limit_steps)
{
    const uint32_t cap = VCU_DEBOUNCE_UP * (uint32_t)limit_steps;
    return (cap > UINT8_MAX) ? UINT8_MAX : (uint8_t)cap;
}

/*@ assigns \nothing; */
static inline uint8_t vcu_debounce(uint8_t run, uint8_t deviates, uint8_t limit_steps)
{
    const uint32_t cap = vcu_debounce_cap(limit_steps);
    uint32_t next = run;
    if (deviates != 0u) {
        next = ((next + VCU_DEBOUNCE_UP) < cap) ? (next + VCU_DEBOUNCE_UP) : cap;
    } else if (next > 0u) {
        next--;
    } else {
        /* agreeing and at rest */
    }
    return (uint8_t)next;
}

#endif /* VCU_FXP_H */
