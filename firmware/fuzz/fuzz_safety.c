/* libFuzzer harness (c): the safety layer's hooks on arbitrary proposals, checked by
 * an oracle written from docs/safety.md (fuzz_safety.h; README.md gives the format). */
#include "fuzz_safety.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vcu_safety.h"
#include "gen/vcu_maps_gen.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* ---- the documented defaults ------------------------------------------------------ *
 * The oracle's thresholds, written from docs/safety.md's rule table (and, for the two
 * entries the table names without a value, docs/calibration.md). The oracle uses these
 * and never the calibration; spec_calib() compares them once with the calibration the
 * layer is given, so a changed default is reported rather than followed. */
#define SPEC_PEDAL_MAX_PML   1000  /* R5: accelerator raw > 100 % is out of range */
#define SPEC_DEADBAND_PML    5     /* R1: brake pedal > 0.5 %; R5: released at or below */
#define SPEC_BOTH_PML        50    /* R1: both pedals > 5 % */
#define SPEC_BRK_TRQ_MAX_NM  6700  /* R2: pedal x 6700 Nm at the shaft */
#define SPEC_REGEN_SPD_MIN   30    /* R3: regeneration only above 30 rpm */
#define SPEC_ENG_SPD_MIN     1200  /* R4: clutch closes / engine torque from 1200 rpm */
#define SPEC_CLUTCH_HOLD_MIN 500   /* R4: a closed clutch opens below 500 rpm */
#define SPEC_ENG_PLAUS_RPM   150   /* R4b: 150 rpm ... */
#define SPEC_ENG_PLAUS_STEPS 10    /* ... for 100 ms */
#define SPEC_TRQ_MON_TOL_DNM 500   /* torque monitoring: 50 Nm ... */
#define SPEC_TRQ_MON_TOL_PCT 10    /* ... + 10 % ... */
#define SPEC_TRQ_MON_STEPS   10    /* ... for 100 ms */
#define SPEC_BMS_TOL_W       500.0 /* R7: 0.5 kW ... */
#define SPEC_BMS_TOL_PCT     3.0   /* ... + 3 % of the power moved */
#define SPEC_ETA_PCT         90.0  /* R7: eta_elec_pct (calibration.md: 90 %) */
#define SPEC_AUX_W           3000  /* R7: the auxiliary load (calibration.md: 3 kW) */
#define SPEC_RATE_DNM        1500  /* R8: 150 Nm per step */
/* The oracle's allowance for the layer's fixed-point rounding in R7 (not a rule). */
#define ROUND_W   20.0
#define ROUND_REL 1e-4

static const char *const check_names[FS_C_COUNT] = {
    "calib",    "rx-acc",  "rx-flags", "R5-drive", "R1-tm",    "R1-apu",   "R2",    "R3",
    "R4-close", "R4-hold", "R4-fuel",  "R4-side",  "R4-apu",   "R4b",      "R6-tm", "R6-isg",
    "R6-eng",   "R7-dis",  "R7-chg",   "R8",       "take-trq", "take-cmd", "safe"};
static const char *const check_rules[FS_C_COUNT] = {"CALIB", "R5", "R5", "R5", "R1",   "R1",   "R2",  "R3",
                                                    "R4",    "R4", "R4", "R4", "R4",   "R4b",  "R6",  "R6",
                                                    "R6",    "R7", "R7", "R8", "TAKE", "TAKE", "SAFE"};

const char *fs_check_name(uint32_t check)
{
    return (check < FS_C_COUNT) ? check_names[check] : "?";
}

/* ---- reporting -------------------------------------------------------------------- */

/* The state a check saw: the inputs, the proposal as the layer got it, the final
 * command, what rx returned. The self-test's tampering changes these copies only. */
typedef struct {
    vcu_inputs_t in;
    vcu_outputs_t prop;
    vcu_outputs_t cmd;
    uint16_t acc;
    uint32_t rx_faults;
    uint8_t drive_ok; /* the oracle's verdict before tx */
} fs_view_t;

static void print_cmd(const char *what, const vcu_outputs_t *o)
{
    fprintf(stderr,
            "  %s: tm %d isg %d eng %d dNm, eng_on %u, eng_spd_req %u rpm, clutch %u, fric %u daNm, flags "
            "0x%08x\n",
            what, o->tm_trq_dNm, o->isg_trq_dNm, o->eng_trq_dNm, (unsigned)o->eng_on,
            (unsigned)o->eng_spd_req_rpm, (unsigned)o->clutch_closed, (unsigned)o->brk_fric_daNm,
            (unsigned)o->fault_flags);
}

static void dump(const fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_inputs_t *i = &v->in;
    const fs_oracle_t *o = &c->o;
    fprintf(stderr,
            "  step %u; valid 0x%03x; acc %u brk %u pml; tm_spd %d rpm, eng_spd (ECU) %d rpm\n"
            "  limits: tm +%u/-%u, isg +%u/-%u dNm; bms dis %u chg %u hW; actuals tm %d isg %d eng %d dNm\n"
            "  oracle: wait %u acc_fault %u override %u brk_held %u; prev clutch %u, prev wheel %d dNm;"
            " rx returned acc %u, faults 0x%08x\n",
            (unsigned)c->step, (unsigned)i->valid, (unsigned)i->acc_pedal_pml, (unsigned)i->brk_pedal_pml,
            i->tm_spd_rpm, i->eng_spd_rpm, (unsigned)i->tm_trq_mot_max_dNm, (unsigned)i->tm_trq_gen_max_dNm,
            (unsigned)i->isg_trq_mot_max_dNm, (unsigned)i->isg_trq_gen_max_dNm, (unsigned)i->p_dis_max_hW,
            (unsigned)i->p_chg_max_hW, i->tm_trq_act_dNm, i->isg_trq_act_dNm, i->eng_trq_act_dNm,
            (unsigned)o->release_wait, (unsigned)o->acc_fault, (unsigned)o->override,
            (unsigned)o->brk_held_pml, (unsigned)o->prev_clutch, (int)o->prev_drive_dNm, (unsigned)v->acc,
            (unsigned)v->rx_faults);
    print_cmd("proposal", &v->prop);
    print_cmd("final   ", &v->cmd);
}

/* 1 when the comma-separated list in environment variable var names the check or its
 * rule (case-insensitive). */
static uint8_t listed(const char *var, uint32_t check)
{
    const char *w = getenv(var);
    if (w == NULL) {
        return 0u;
    }
    while (*w != '\0') {
        const char *end = strchr(w, ',');
        const size_t len = (end != NULL) ? (size_t)(end - w) : strlen(w);
        const char *names[2] = {check_names[check], check_rules[check]};
        for (uint32_t k = 0u; k < 2u; k++) {
            size_t i = 0u;
            while ((i < len) && (names[k][i] != '\0') &&
                   ((names[k][i] | 0x20) == (w[i] | 0x20))) { /* ASCII case fold */
                i++;
            }
            if ((i == len) && (names[k][i] == '\0')) {
                return 1u;
            }
        }
        w += len;
        w += (*w == ',') ? 1 : 0;
    }
    return 0u;
}

/* FUZZ_WAIVE=R7,take-trq,...: these are reported once per process instead of stopping
 * the run; FUZZ_ONLY=R8,...: every check not listed is (for minimising one finding). */
static uint8_t waived(uint32_t check)
{
    const char *only = getenv("FUZZ_ONLY");
    return (uint8_t)((listed("FUZZ_WAIVE", check) != 0u) ||
                     ((only != NULL) && (only[0] != '\0') && (listed("FUZZ_ONLY", check) == 0u)));
}

#if defined(__GNUC__)
__attribute__((format(printf, 4, 5)))
#endif
static void
violation(fs_ctx_t *c, uint32_t check, const fs_view_t *v, const char *fmt, ...)
{
    static uint32_t waived_seen;
    if ((c->abort_on_violation != 0u) && (waived(check) != 0u)) {
        if ((waived_seen & (1u << check)) == 0u) {
            waived_seen |= 1u << check;
            fprintf(stderr, "fuzz_safety: waived (%s) %s, first seen at step %u\n",
                    (listed("FUZZ_WAIVE", check) != 0u) ? "FUZZ_WAIVE" : "FUZZ_ONLY", check_names[check],
                    (unsigned)c->step);
        }
        return;
    }
    c->found |= 1u << check;
    c->count[check]++;
    if ((c->abort_on_violation == 0u) && (c->verbose == 0u)) {
        return;
    }
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "fuzz_safety: VIOLATION %s (%s): ", check_names[check], check_rules[check]);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    if (v != NULL) {
        dump(c, v);
    }
    if (c->abort_on_violation != 0u) {
        abort(); /* libFuzzer keeps the input as crash-*; the message names the check */
    }
}

/* ---- the oracle's arithmetic ------------------------------------------------------ */

static int32_t imax(int32_t a, int32_t b)
{
    return (a > b) ? a : b;
}

static int32_t imin(int32_t a, int32_t b)
{
    return (a < b) ? a : b;
}

static int32_t iabs(int32_t a)
{
    return (a < 0) ? -a : a;
}

/* Upper bound of a generated table (component data) at x, clamped at both ends; the
 * interpolation rounds up, so it is never stricter than any rounding of it. */
static int32_t table_ceil(const vcu_lut_t *t, int32_t x)
{
    const uint32_t last = (uint32_t)t->n - 1u;
    if (x <= t->x[0]) {
        return t->y[0];
    }
    if (x >= t->x[last]) {
        return t->y[last];
    }
    uint32_t i = 1u;
    while (x > t->x[i]) {
        i++;
    }
    const int64_t dx = (int64_t)t->x[i] - t->x[i - 1u];
    const int64_t num = ((int64_t)t->y[i] - t->y[i - 1u]) * ((int64_t)x - t->x[i - 1u]);
    const int64_t q = num / dx + ((((num % dx) != 0) && (num > 0)) ? 1 : 0);
    return (int32_t)(t->y[i - 1u] + q);
}

/* Electric power (W, > 0 drawn) of a machine at a torque and the speed it turns:
 * mechanical power divided by the efficiency when motoring, times it when generating. */
static double elec_W(int32_t trq_dNm, int32_t rpm)
{
    const double mech = (double)trq_dNm * 0.1 * (double)rpm * (2.0 * 3.14159265358979323846 / 60.0);
    return (mech > 0.0) ? mech * 100.0 / SPEC_ETA_PCT : mech * SPEC_ETA_PCT / 100.0;
}

static int32_t wheel_dNm(const vcu_outputs_t *o)
{
    return (int32_t)o->tm_trq_dNm +
           ((o->clutch_closed != 0u) ? ((int32_t)o->eng_trq_dNm + o->isg_trq_dNm) : 0);
}

/* Positive torque towards the wheels: the drive motor, or clutched the engine or a
 * motoring ISG. */
static uint8_t drives(const vcu_outputs_t *o)
{
    return (uint8_t)((o->tm_trq_dNm > 0) ||
                     ((o->clutch_closed != 0u) && ((o->eng_trq_dNm > 0) || (o->isg_trq_dNm > 0))));
}

static uint8_t fresh(const vcu_inputs_t *in, uint16_t src)
{
    return (uint8_t)((in->valid & src) != 0u);
}

/* A torque the layer let through for one it was proposed: 0, or the same sign and no
 * larger. */
static uint8_t taken_away(int32_t proposed, int32_t final)
{
    return (uint8_t)((final == 0) || ((final > 0) && (proposed >= final)) ||
                     ((final < 0) && (proposed <= final)));
}

/* The default calibration the layer runs on, against the documented values. */
static void spec_calib(fs_ctx_t *c, const vcu_calib_t *cal)
{
    vcu_calib_t k = *cal;
    if (c->tamper == 1u + FS_C_CALIB) {
        k.drive_rate_max_dNm_per_step++;
    }
    const struct {
        int32_t have;
        int32_t spec;
        const char *name;
    } t[] = {
        {k.pedal_deadband_pml, SPEC_DEADBAND_PML, "pedal_deadband_pml"},
        {k.pedal_both_pml, SPEC_BOTH_PML, "pedal_both_pml"},
        {k.brk_trq_max_Nm, SPEC_BRK_TRQ_MAX_NM, "brk_trq_max_Nm"},
        {k.regen_spd_min_rpm, SPEC_REGEN_SPD_MIN, "regen_spd_min_rpm"},
        {k.eng_spd_min_rpm, SPEC_ENG_SPD_MIN, "eng_spd_min_rpm"},
        {k.clutch_hold_min_rpm, SPEC_CLUTCH_HOLD_MIN, "clutch_hold_min_rpm"},
        {k.eng_spd_plaus_rpm, SPEC_ENG_PLAUS_RPM, "eng_spd_plaus_rpm"},
        {k.eng_spd_plaus_steps, SPEC_ENG_PLAUS_STEPS, "eng_spd_plaus_steps"},
        {k.trq_mon_tol_dNm, SPEC_TRQ_MON_TOL_DNM, "trq_mon_tol_dNm"},
        {k.trq_mon_tol_pct, SPEC_TRQ_MON_TOL_PCT, "trq_mon_tol_pct"},
        {k.trq_mon_steps, SPEC_TRQ_MON_STEPS, "trq_mon_steps"},
        {(int32_t)k.bms_pwr_tol_hW * 100, (int32_t)SPEC_BMS_TOL_W, "bms_pwr_tol_hW x 100"},
        {k.bms_pwr_tol_pct, (int32_t)SPEC_BMS_TOL_PCT, "bms_pwr_tol_pct"},
        {k.eta_elec_pct, (int32_t)SPEC_ETA_PCT, "eta_elec_pct"},
        {(int32_t)k.aux_pwr_hW * 100, SPEC_AUX_W, "aux_pwr_hW x 100"},
        {k.drive_rate_max_dNm_per_step, SPEC_RATE_DNM, "drive_rate_max_dNm_per_step"},
    };
    for (size_t i = 0u; i < sizeof t / sizeof t[0]; i++) {
        if (t[i].have != t[i].spec) {
            violation(c, FS_C_CALIB, NULL,
                      "%s is %d, docs/safety.md's default %d (update the oracle with the doc)", t[i].name,
                      (int)t[i].have, (int)t[i].spec);
        }
    }
}

/* ---- the driver model ------------------------------------------------------------- */

/* This step's inputs, before either hook runs: the held brake, the range fault and the
 * override from a fresh pedal frame; the release latch set by a lost source that cuts
 * torque or a range fault, cleared by a fresh frame with the accelerator released. */
static void driver_update(fs_oracle_t *o, const vcu_inputs_t *in)
{
    uint8_t released = 0u;
    if (fresh(in, VCU_SRC_PEDAL) != 0u) {
        const uint16_t acc = in->acc_pedal_pml;
        const uint16_t brk = (uint16_t)imin(in->brk_pedal_pml, SPEC_PEDAL_MAX_PML);
        released = (uint8_t)(acc <= SPEC_DEADBAND_PML);
        o->brk_held_pml = brk;
        if (acc > SPEC_PEDAL_MAX_PML) {
            o->acc_fault = 1u;
        } else if (released != 0u) {
            o->acc_fault = 0u;
        }
        if ((acc > SPEC_BOTH_PML) && (brk > SPEC_BOTH_PML)) {
            o->override = 1u;
        } else if (released != 0u) {
            o->override = 0u;
        }
    }
    const uint16_t cut = VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM | VCU_SRC_PEDAL;
    if (((in->valid & cut) != cut) || (o->acc_fault != 0u)) {
        o->release_wait = 1u;
    } else if (released != 0u) {
        o->release_wait = 0u;
    }
}

/* ---- the checks ------------------------------------------------------------------- */

static void check_rx(fs_ctx_t *c, const fs_view_t *v)
{
    const fs_oracle_t *o = &c->o;
    if ((v->drive_ok == 0u) && (v->acc != 0u)) {
        violation(c, FS_C_RX_ACC, v, "rx handed on accelerator %u pml while drive is inhibited",
                  (unsigned)v->acc);
    }
    /* The other way only while the layer has not reported TORQUE_MON: the oracle does
     * not model torque monitoring, whose recovery waits for a release of its own. */
    if ((v->drive_ok != 0u) && (v->acc != v->in.acc_pedal_pml) && !((v->acc == 0u) && (o->tmon_seen != 0u))) {
        violation(c, FS_C_RX_ACC, v, "rx returned accelerator %u pml, the driver gives %u with drive allowed",
                  (unsigned)v->acc, (unsigned)v->in.acc_pedal_pml);
    }
    if ((((v->rx_faults & VCU_F_ACC_RANGE) != 0u) != (o->acc_fault != 0u)) ||
        (((v->rx_faults & VCU_F_PEDAL_BOTH) != 0u) != (o->override != 0u))) {
        violation(c, FS_C_RX_FLAGS, v, "rx flags ACC_RANGE %u PEDAL_BOTH %u, the driver model %u %u",
                  (unsigned)((v->rx_faults & VCU_F_ACC_RANGE) != 0u),
                  (unsigned)((v->rx_faults & VCU_F_PEDAL_BOTH) != 0u), (unsigned)o->acc_fault,
                  (unsigned)o->override);
    }
}

static void check_safe_and_driver(fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_inputs_t *in = &v->in;
    const vcu_outputs_t *x = &v->cmd;
    const fs_oracle_t *o = &c->o;
    /* Safe stop: the drive motor or the battery lost, the strategy's SAFE_STOP, or the
     * layer's own torque-monitoring fault (whose reaction is safe stop). */
    const uint8_t stop = (uint8_t)((fresh(in, VCU_SRC_TM) == 0u) || (fresh(in, VCU_SRC_BMS) == 0u) ||
                                   ((v->prop.fault_flags & VCU_F_SAFE_STOP) != 0u) ||
                                   ((x->fault_flags & VCU_F_TORQUE_MON) != 0u));
    if ((stop != 0u) &&
        ((x->tm_trq_dNm != 0) || (x->isg_trq_dNm != 0) || (x->eng_trq_dNm != 0) || (x->eng_on != 0u) ||
         (x->clutch_closed != 0u) || ((x->fault_flags & VCU_F_SAFE_STOP) == 0u))) {
        violation(c, FS_C_SAFE, v,
                  "safe stop (TM %u BMS %u, SAFE_STOP proposed %u, TORQUE_MON %u) not commanded",
                  (unsigned)fresh(in, VCU_SRC_TM), (unsigned)fresh(in, VCU_SRC_BMS),
                  (unsigned)((v->prop.fault_flags & VCU_F_SAFE_STOP) != 0u),
                  (unsigned)((x->fault_flags & VCU_F_TORQUE_MON) != 0u));
    }
    if ((v->drive_ok == 0u) && (drives(x) != 0u)) {
        violation(c, FS_C_R5, v,
                  "drive torque while drive is inhibited (wait %u, range %u, override %u, pedal %u)",
                  (unsigned)o->release_wait, (unsigned)o->acc_fault, (unsigned)o->override,
                  (unsigned)fresh(in, VCU_SRC_PEDAL));
    }
}

static void check_brake(fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_outputs_t *x = &v->cmd;
    const fs_oracle_t *o = &c->o;
    const uint8_t braking = (uint8_t)((o->brk_held_pml > SPEC_DEADBAND_PML) || (o->override != 0u));
    if ((braking != 0u) && (x->tm_trq_dNm > 0)) {
        violation(c, FS_C_R1_TM, v, "brake (held %u pml, override %u): drive motor %d dNm > 0",
                  (unsigned)o->brk_held_pml, (unsigned)o->override, x->tm_trq_dNm);
    }
    if ((braking != 0u) && (x->clutch_closed != 0u) && ((x->eng_trq_dNm != 0) || (x->isg_trq_dNm > 0))) {
        violation(c, FS_C_R1_APU, v, "brake, clutch closed: engine %d dNm, ISG %d dNm", x->eng_trq_dNm,
                  x->isg_trq_dNm);
    }
    if (o->brk_held_pml > SPEC_DEADBAND_PML) {
        const int64_t demand_dNm = ((int64_t)o->brk_held_pml * SPEC_BRK_TRQ_MAX_NM) / 100;
        const int64_t regen_dNm = imax(-wheel_dNm(x), 0);
        const int64_t fric_dNm = (demand_dNm > regen_dNm) ? demand_dNm - regen_dNm : 0;
        const int64_t need_daNm = (fric_dNm * VCU_MAP_FINAL_DRIVE_X100) / 10000;
        if ((int64_t)x->brk_fric_daNm < need_daNm) {
            violation(c, FS_C_R2, v,
                      "friction %u daNm < (demand %lld - regen %lld dNm) at the wheels = %lld daNm",
                      (unsigned)x->brk_fric_daNm, (long long)demand_dNm, (long long)regen_dNm,
                      (long long)need_daNm);
        }
    }
    if ((x->tm_trq_dNm < 0) && (v->in.tm_spd_rpm <= SPEC_REGEN_SPD_MIN)) {
        violation(c, FS_C_R3, v, "drive motor %d dNm at shaft %d rpm <= %d", x->tm_trq_dNm, v->in.tm_spd_rpm,
                  SPEC_REGEN_SPD_MIN);
    }
}

static void check_engine(fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_inputs_t *in = &v->in;
    const vcu_outputs_t *x = &v->cmd;
    const fs_oracle_t *o = &c->o;
    const int32_t shaft = in->tm_spd_rpm;
    if ((x->clutch_closed != 0u) && (o->prev_clutch == 0u) && (shaft < SPEC_ENG_SPD_MIN)) {
        violation(c, FS_C_R4_CLOSE, v, "clutch closing at shaft %d rpm < %d", (int)shaft, SPEC_ENG_SPD_MIN);
    }
    if ((x->clutch_closed != 0u) && (o->prev_clutch != 0u) && (shaft < SPEC_CLUTCH_HOLD_MIN)) {
        violation(c, FS_C_R4_HOLD, v, "clutch held at shaft %d rpm < %d", (int)shaft, SPEC_CLUTCH_HOLD_MIN);
    }
    if ((x->eng_trq_dNm > 0) && ((fresh(in, VCU_SRC_ENG) == 0u) || (in->eng_spd_rpm < SPEC_ENG_SPD_MIN) ||
                                 ((x->clutch_closed != 0u) && (shaft < SPEC_ENG_SPD_MIN)))) {
        violation(c, FS_C_R4_FUEL, v, "engine %d dNm with the ECU %s at %d rpm, clutch %u, shaft %d rpm",
                  x->eng_trq_dNm, (fresh(in, VCU_SRC_ENG) != 0u) ? "fresh" : "lost", in->eng_spd_rpm,
                  (unsigned)x->clutch_closed, (int)shaft);
    }
    if (((fresh(in, VCU_SRC_ENG) == 0u) || (fresh(in, VCU_SRC_ISG) == 0u)) &&
        ((x->eng_trq_dNm != 0) || (x->isg_trq_dNm != 0) || (x->eng_on != 0u) || (x->clutch_closed != 0u))) {
        violation(c, FS_C_R4_SIDE, v, "engine side lost (ENG %u ISG %u), yet engine, ISG or clutch commanded",
                  (unsigned)fresh(in, VCU_SRC_ENG), (unsigned)fresh(in, VCU_SRC_ISG));
    }
    if ((x->clutch_closed == 0u) &&
        ((x->eng_trq_dNm < 0) || (x->eng_trq_dNm > imax(-(int32_t)x->isg_trq_dNm, 0)))) {
        violation(c, FS_C_R4_APU, v, "clutch open: engine %d dNm, the ISG absorbs %d", x->eng_trq_dNm,
                  (int)imax(-(int32_t)x->isg_trq_dNm, 0));
    }
    if (((x->fault_flags & VCU_F_ENG_SPEED_IMPLAUSIBLE) != 0u) &&
        ((x->eng_trq_dNm != 0) || (x->eng_on != 0u) || (x->clutch_closed != 0u))) {
        violation(c, FS_C_R4B, v, "ENG_SPEED_IMPLAUSIBLE, yet engine %d dNm, on %u, clutch %u",
                  x->eng_trq_dNm, (unsigned)x->eng_on, (unsigned)x->clutch_closed);
    }
}

static void check_limits(fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_inputs_t *in = &v->in;
    const vcu_outputs_t *x = &v->cmd;
    const int32_t shaft = in->tm_spd_rpm;
    const int32_t curve = table_ceil(&vcu_map_tm_max, iabs(shaft));
    const uint8_t tl = fresh(in, VCU_SRC_TM_LIM);
    const int32_t tm_hi = (tl != 0u) ? imin(in->tm_trq_mot_max_dNm, curve) : 0;
    const int32_t tm_lo = (tl != 0u) ? -imin(in->tm_trq_gen_max_dNm, curve) : 0;
    if ((x->tm_trq_dNm > tm_hi) || (x->tm_trq_dNm < tm_lo)) {
        violation(c, FS_C_R6_TM, v, "drive motor %d dNm outside [%d, %d] (limits %s, curve %d at %d rpm)",
                  x->tm_trq_dNm, (int)tm_lo, (int)tm_hi, (tl != 0u) ? "fresh" : "lost", (int)curve,
                  (int)iabs(shaft));
    }
    const uint8_t il = fresh(in, VCU_SRC_ISG_LIM);
    const int32_t isg_hi = (il != 0u) ? (int32_t)in->isg_trq_mot_max_dNm : 0;
    const int32_t isg_lo = (il != 0u) ? -(int32_t)in->isg_trq_gen_max_dNm : 0;
    if ((x->isg_trq_dNm > isg_hi) || (x->isg_trq_dNm < isg_lo)) {
        violation(c, FS_C_R6_ISG, v, "ISG %d dNm outside [%d, %d]", x->isg_trq_dNm, (int)isg_lo, (int)isg_hi);
    }
    const int32_t n_eng = (x->clutch_closed != 0u) ? shaft : (int32_t)in->eng_spd_rpm;
    const int32_t eng_hi = table_ceil(&vcu_map_eng_full, n_eng);
    if ((x->eng_trq_dNm < 0) || (x->eng_trq_dNm > eng_hi)) {
        violation(c, FS_C_R6_ENG, v, "engine %d dNm outside [0, %d] (full load at %d rpm)", x->eng_trq_dNm,
                  (int)eng_hi, (int)n_eng);
    }
}

static void check_battery(fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_inputs_t *in = &v->in;
    const vcu_outputs_t *x = &v->cmd;
    const int32_t shaft = in->tm_spd_rpm;
    const uint8_t bl = fresh(in, VCU_SRC_BMS_LIM);
    /* The discharge allowance cannot go below 0: the layer only takes torque away, and
     * no command at all must always be allowed. */
    const double dis = (bl != 0u) ? (double)imax((int32_t)in->p_dis_max_hW * 100 - SPEC_AUX_W, 0) : 0.0;
    const double chg = (bl != 0u) ? (double)in->p_chg_max_hW * 100.0 + SPEC_AUX_W : 0.0;
    /* The ISG turns with the shaft when clutched, else at the engine's speed (the ECU's
     * report): what it really draws, not what the strategy's set-point says. */
    const int32_t n_isg = (x->clutch_closed != 0u) ? shaft : (int32_t)in->eng_spd_rpm;
    const double p_tm = elec_W(x->tm_trq_dNm, shaft);
    const double p_isg = elec_W(x->isg_trq_dNm, n_isg);
    const double p = p_tm + p_isg;
    const double moved = ((p_tm < 0.0) ? -p_tm : p_tm) + ((p_isg < 0.0) ? -p_isg : p_isg);
    const double tol = SPEC_BMS_TOL_W + moved * SPEC_BMS_TOL_PCT / 100.0 + ROUND_W + moved * ROUND_REL;
    /* for the message: the ISG judged at the set-point instead */
    const double p_sp =
        p_tm + elec_W(x->isg_trq_dNm, (x->clutch_closed != 0u) ? shaft : (int32_t)x->eng_spd_req_rpm);
    if (p > dis + tol) {
        violation(c, FS_C_R7_DIS, v,
                  "drawing %.0f W (tm %.0f at %d rpm, isg %.0f at %d rpm) > discharge %.0f + tol %.0f W"
                  " (limits %s; with the ISG at its set-point %.0f W)",
                  p, p_tm, (int)shaft, p_isg, (int)n_isg, dis, tol, (bl != 0u) ? "fresh" : "lost", p_sp);
    }
    if (p < -(chg + tol)) {
        violation(c, FS_C_R7_CHG, v,
                  "charging %.0f W (tm %.0f at %d rpm, isg %.0f at %d rpm) > charge %.0f + tol %.0f W"
                  " (limits %s; with the ISG at its set-point %.0f W)",
                  -p, p_tm, (int)shaft, p_isg, (int)n_isg, chg, tol, (bl != 0u) ? "fresh" : "lost", -p_sp);
    }
}

static void check_rate_and_take(fs_ctx_t *c, const fs_view_t *v)
{
    const vcu_outputs_t *x = &v->cmd;
    const vcu_outputs_t *p = &v->prop;
    const int32_t wheel = wheel_dNm(x);
    if (wheel > c->o.prev_drive_dNm + SPEC_RATE_DNM) {
        violation(c, FS_C_R8, v, "torque at the wheels %d dNm rose from %d by more than %d", (int)wheel,
                  (int)c->o.prev_drive_dNm, SPEC_RATE_DNM);
    }
    if ((taken_away(p->tm_trq_dNm, x->tm_trq_dNm) == 0u) ||
        (taken_away(p->isg_trq_dNm, x->isg_trq_dNm) == 0u) ||
        (taken_away(p->eng_trq_dNm, x->eng_trq_dNm) == 0u)) {
        violation(c, FS_C_TAKE_TRQ, v, "torque added: tm %d -> %d, isg %d -> %d, eng %d -> %d dNm",
                  p->tm_trq_dNm, x->tm_trq_dNm, p->isg_trq_dNm, x->isg_trq_dNm, p->eng_trq_dNm,
                  x->eng_trq_dNm);
    }
    if ((x->eng_spd_req_rpm > p->eng_spd_req_rpm) || (x->eng_on > p->eng_on) ||
        (x->clutch_closed > p->clutch_closed) || (x->brk_fric_daNm < p->brk_fric_daNm)) {
        violation(c, FS_C_TAKE_CMD, v,
                  "raised: engine speed request %u -> %u, on %u -> %u, clutch %u -> %u;"
                  " friction %u -> %u daNm",
                  (unsigned)p->eng_spd_req_rpm, (unsigned)x->eng_spd_req_rpm, (unsigned)p->eng_on,
                  (unsigned)x->eng_on, (unsigned)p->clutch_closed, (unsigned)x->clutch_closed,
                  (unsigned)p->brk_fric_daNm, (unsigned)x->brk_fric_daNm);
    }
}

/* ---- self-test faults --------------------------------------------------------------- *
 * Each makes the checked copy wrong in the way one check forbids, where the step gives
 * it a chance; the self-test requires that check to report more than without it. */
static int16_t sat16(int32_t x)
{
    return (int16_t)((x > 32767) ? 32767 : ((x < -32768) ? -32768 : x));
}

static void tamper(const fs_ctx_t *c, fs_view_t *v)
{
    const fs_oracle_t *o = &c->o;
    vcu_outputs_t *x = &v->cmd;
    const vcu_inputs_t *in = &v->in;
    const int32_t shaft = in->tm_spd_rpm;
    if (c->tamper == 0u) {
        return;
    }
    switch ((fs_check_t)(c->tamper - 1u)) {
    case FS_C_RX_ACC:
        if (v->drive_ok == 0u) {
            v->acc = (in->acc_pedal_pml != 0u) ? in->acc_pedal_pml : 1u;
        }
        break;
    case FS_C_RX_FLAGS:
        v->rx_faults ^= VCU_F_ACC_RANGE;
        break;
    case FS_C_R5:
        if (v->drive_ok == 0u) {
            x->tm_trq_dNm = 1;
        }
        break;
    case FS_C_R1_TM:
        if ((o->brk_held_pml > SPEC_DEADBAND_PML) || (o->override != 0u)) {
            x->tm_trq_dNm = 1;
        }
        break;
    case FS_C_R1_APU:
        if (((o->brk_held_pml > SPEC_DEADBAND_PML) || (o->override != 0u)) && (x->clutch_closed != 0u)) {
            x->isg_trq_dNm = 1;
        }
        break;
    case FS_C_R2:
        if (o->brk_held_pml > SPEC_DEADBAND_PML + 20) {
            x->brk_fric_daNm = 0u;
        }
        break;
    case FS_C_R3:
        if (shaft <= SPEC_REGEN_SPD_MIN) {
            x->tm_trq_dNm = -1;
        }
        break;
    case FS_C_R4_CLOSE:
        if ((o->prev_clutch == 0u) && (shaft < SPEC_ENG_SPD_MIN)) {
            x->clutch_closed = 1u;
        }
        break;
    case FS_C_R4_HOLD:
        if ((o->prev_clutch != 0u) && (shaft < SPEC_CLUTCH_HOLD_MIN)) {
            x->clutch_closed = 1u;
        }
        break;
    case FS_C_R4_FUEL:
        if ((fresh(in, VCU_SRC_ENG) == 0u) || (in->eng_spd_rpm < SPEC_ENG_SPD_MIN)) {
            x->eng_trq_dNm = 1;
        }
        break;
    case FS_C_R4_SIDE:
        if ((fresh(in, VCU_SRC_ENG) == 0u) || (fresh(in, VCU_SRC_ISG) == 0u)) {
            x->eng_on = 1u;
        }
        break;
    case FS_C_R4_APU:
        if (x->clutch_closed == 0u) {
            x->eng_trq_dNm = sat16(imax(-(int32_t)x->isg_trq_dNm, 0) + 1);
        }
        break;
    case FS_C_R4B:
        if (x->clutch_closed != 0u) {
            x->fault_flags |= VCU_F_ENG_SPEED_IMPLAUSIBLE;
        }
        break;
    case FS_C_R6_TM: {
        const int32_t curve = table_ceil(&vcu_map_tm_max, iabs(shaft));
        x->tm_trq_dNm =
            (fresh(in, VCU_SRC_TM_LIM) != 0u) ? sat16(imin(in->tm_trq_mot_max_dNm, curve) + 1) : (int16_t)1;
        break;
    }
    case FS_C_R6_ISG:
        x->isg_trq_dNm =
            (fresh(in, VCU_SRC_ISG_LIM) != 0u) ? sat16((int32_t)in->isg_trq_mot_max_dNm + 1) : (int16_t)1;
        break;
    case FS_C_R6_ENG:
        x->eng_trq_dNm = sat16(
            table_ceil(&vcu_map_eng_full, (x->clutch_closed != 0u) ? shaft : (int32_t)in->eng_spd_rpm) + 1);
        break;
    case FS_C_R7_DIS: /* 3277 Nm at 1500 rpm draw 572 kW; the generator's limits reach 311 kW */
        if (shaft >= 1500) {
            x->tm_trq_dNm = 32767;
            x->isg_trq_dNm = 0;
        }
        break;
    case FS_C_R7_CHG: /* ... and generate 463 kW; the charge limits reach 314 kW */
        if (shaft >= 1500) {
            x->tm_trq_dNm = -32767;
            x->isg_trq_dNm = 0;
        }
        break;
    case FS_C_R8:
        x->tm_trq_dNm = sat16(o->prev_drive_dNm + SPEC_RATE_DNM + 1 -
                              ((x->clutch_closed != 0u) ? ((int32_t)x->eng_trq_dNm + x->isg_trq_dNm) : 0));
        break;
    case FS_C_TAKE_TRQ:
        if ((v->prop.tm_trq_dNm > 0) && (v->prop.tm_trq_dNm < 32767)) {
            x->tm_trq_dNm = (int16_t)(v->prop.tm_trq_dNm + 1);
        } else if (v->prop.tm_trq_dNm < 0) {
            x->tm_trq_dNm = (int16_t)(-v->prop.tm_trq_dNm / 2);
        }
        break;
    case FS_C_TAKE_CMD:
        if (v->prop.eng_spd_req_rpm < 65535u) {
            x->eng_spd_req_rpm = (uint16_t)(v->prop.eng_spd_req_rpm + 1u);
        }
        break;
    case FS_C_SAFE:
        x->fault_flags &= ~VCU_F_SAFE_STOP;
        break;
    default: /* FS_C_CALIB: spec_calib() */
        break;
    }
}

/* ---- decoding ------------------------------------------------------------------------ */

typedef struct {
    const uint8_t *p;
    size_t n;
    size_t i;
} reader_t;

static uint8_t u8(reader_t *r)
{
    return (r->i < r->n) ? r->p[r->i++] : 0u;
}

static uint16_t u16le(reader_t *r)
{
    const uint32_t lo = u8(r);
    return (uint16_t)(lo | ((uint32_t)u8(r) << 8));
}

/* An int16 kept as it is within [lo, hi] (so comparisons the fuzzer traces map back to
 * the input); outside, folded in by the remainder: beyond hi into [0, hi], below lo
 * into [lo, 0] when neg_fold (the sign kept), else into [lo, hi]. */
static int16_t fold(uint16_t raw, int32_t lo, int32_t hi, uint8_t neg_fold)
{
    const int32_t s = (int16_t)raw;
    if (s > hi) {
        return (int16_t)(s % (hi + 1));
    }
    if (s < lo) {
        return (int16_t)((neg_fold != 0u) ? -((-s) % (1 - lo)) : (lo + ((-s) % (hi - lo + 1))));
    }
    return (int16_t)s;
}

static uint16_t dec_acc(uint8_t a)
{
    if (a < 64u) {
        return 0u; /* released: a quarter of the steps */
    }
    if (a < 80u) {
        return (uint16_t)(a - 64u); /* about the deadband */
    }
    if (a < 240u) {
        return (uint16_t)(((uint32_t)a - 80u) * 1000u / 159u);
    }
    return (uint16_t)(1001u + ((uint32_t)a - 240u) * 22u / 15u); /* out of range, up to 1023 */
}

static uint16_t dec_brk(uint8_t b)
{
    if (b < 160u) {
        return 0u;
    }
    if (b < 176u) {
        return (uint16_t)(b - 160u);
    }
    if (b < 252u) {
        return (uint16_t)(((uint32_t)b - 176u) * 1000u / 75u);
    }
    return (uint16_t)(1001u + ((uint32_t)b - 252u) * 7u);
}

static uint16_t dec_valid(uint8_t ctl)
{
    const uint32_t v = (uint32_t)ctl >> 3;
    if ((ctl & 7u) != 7u) {
        return VCU_SRC_ALL; /* seven steps in eight */
    }
    if (v < 9u) {
        return (uint16_t)(VCU_SRC_ALL & ~(1u << v));
    }
    if (v < 18u) {
        return (uint16_t)(VCU_SRC_ALL & ~((1u << (v - 9u)) | (1u << ((v - 5u) % 9u))));
    }
    return (uint16_t)(((v - 18u) * 0x49u) & VCU_SRC_ALL);
}

static uint16_t dec_limit(uint8_t b, uint32_t scale)
{
    return (uint16_t)(b * scale);
}

static uint16_t dec_bms(uint8_t b)
{
    return (uint16_t)((b < 16u) ? 0u : ((uint32_t)b - 16u) * 13u);
}

/* One step (FS_STEP_LEN bytes; README.md). The actual torques follow the previous
 * final command unless the step makes them deviate. */
static void decode_step(reader_t *r, const vcu_outputs_t *last, vcu_inputs_t *in, vcu_outputs_t *p)
{
    memset(in, 0, sizeof *in);
    memset(p, 0, sizeof *p);
    in->valid = dec_valid(u8(r));
    in->acc_pedal_pml = dec_acc(u8(r));
    in->brk_pedal_pml = dec_brk(u8(r));
    const uint16_t spd = u16le(r);
    in->tm_spd_rpm = fold(spd, -800, 3200, 0u);
    const uint16_t e = u16le(r);
    const int32_t shaft = in->tm_spd_rpm;
    switch (e >> 14) {
    case 0u: /* with the shaft (clutched, agreeing) */
        in->eng_spd_rpm = (int16_t)imax(shaft, 0);
        break;
    case 1u: /* near the shaft */
        in->eng_spd_rpm = (int16_t)imax(shaft + (int32_t)((e & 0x3FFFu) % 801u) - 400, 0);
        break;
    default: { /* its own, up to 3200 rpm */
        const uint32_t n = e & 0x7FFFu;
        in->eng_spd_rpm = (int16_t)((n > 3200u) ? n % 3201u : n);
        break;
    }
    }
    in->tm_trq_mot_max_dNm = dec_limit(u8(r), 120u); /* up to 30600: beyond the torque curve */
    in->tm_trq_gen_max_dNm = dec_limit(u8(r), 120u);
    in->isg_trq_mot_max_dNm = dec_limit(u8(r), 30u);
    in->isg_trq_gen_max_dNm = dec_limit(u8(r), 30u);
    in->p_dis_max_hW = dec_bms(u8(r));
    in->p_chg_max_hW = dec_bms(u8(r));
    const uint8_t act = u8(r);
    const int32_t dev = (act < 224u) ? 0 : ((int32_t)act - 223) * 600;
    in->tm_trq_act_dNm = sat16(last->tm_trq_dNm + dev);
    in->isg_trq_act_dNm = sat16(last->isg_trq_dNm - dev);
    in->eng_trq_act_dNm = sat16(last->eng_trq_dNm + dev);
    in->veh_spd_c01kmh = (uint16_t)(imax(shaft, 0) * 100000 / 30470);
    in->soc_c01pct = 5000u;
    p->tm_trq_dNm = fold(u16le(r), -16000, 16000, 1u);
    p->isg_trq_dNm = fold(u16le(r), -8000, 8000, 1u);
    p->eng_trq_dNm = fold(u16le(r), -2000, 9000, 0u);
    const uint8_t req = u8(r);
    p->eng_spd_req_rpm = (req < 64u)    ? 0u
                         : (req < 128u) ? (uint16_t)imax(in->eng_spd_rpm, 0) /* the engine's speed */
                                        : (uint16_t)(((uint32_t)req - 128u) * 25u);
    const uint8_t fric = u8(r);
    p->brk_fric_daNm = (fric < 192u) ? 0u : (uint16_t)(((uint32_t)fric - 192u) * 60u);
    const uint8_t fl = u8(r);
    p->eng_on = (uint8_t)(fl & 1u);
    p->clutch_closed = (uint8_t)((fl >> 1) & 1u);
    p->fault_flags = (((fl >> 2) & 0x0Fu) == 0x0Fu) ? VCU_F_SAFE_STOP : 0u;
    p->work_mode = (uint8_t)VCU_WM_PURE_ELECTRIC;
}

/* ---- running ------------------------------------------------------------------------- */

static void trace_step(const fs_ctx_t *c, const vcu_inputs_t *in, const vcu_outputs_t *p,
                       const vcu_outputs_t *x, uint16_t acc)
{
    fprintf(stderr,
            "step %u: valid 0x%03x acc %u brk %u tm_spd %d eng_spd %d lim tm %u/%u isg %u/%u bms %u/%u act "
            "%d/%d/%d"
            " -> rx acc %u\n"
            "   proposal tm %d isg %d eng %d on %u req %u clutch %u fric %u flags 0x%x\n"
            "   final    tm %d isg %d eng %d on %u req %u clutch %u fric %u flags 0x%x\n",
            (unsigned)c->step, (unsigned)in->valid, (unsigned)in->acc_pedal_pml, (unsigned)in->brk_pedal_pml,
            in->tm_spd_rpm, in->eng_spd_rpm, (unsigned)in->tm_trq_mot_max_dNm,
            (unsigned)in->tm_trq_gen_max_dNm, (unsigned)in->isg_trq_mot_max_dNm,
            (unsigned)in->isg_trq_gen_max_dNm, (unsigned)in->p_dis_max_hW, (unsigned)in->p_chg_max_hW,
            in->tm_trq_act_dNm, in->isg_trq_act_dNm, in->eng_trq_act_dNm, (unsigned)acc, p->tm_trq_dNm,
            p->isg_trq_dNm, p->eng_trq_dNm, (unsigned)p->eng_on, (unsigned)p->eng_spd_req_rpm,
            (unsigned)p->clutch_closed, (unsigned)p->brk_fric_daNm, (unsigned)p->fault_flags, x->tm_trq_dNm,
            x->isg_trq_dNm, x->eng_trq_dNm, (unsigned)x->eng_on, (unsigned)x->eng_spd_req_rpm,
            (unsigned)x->clutch_closed, (unsigned)x->brk_fric_daNm, (unsigned)x->fault_flags);
}

/* One step as vcu_step() makes it: rx on the inputs, then tx on the proposal (with the
 * lost-source bits and rx's flags added, as the strategy's fault_flags carry them). */
static void run_step(fs_ctx_t *c, const vcu_inputs_t *in, const vcu_outputs_t *proposal)
{
    fs_oracle_t *o = &c->o;
    fs_view_t v;
    driver_update(o, in);
    v.drive_ok = (uint8_t)((fresh(in, VCU_SRC_PEDAL) != 0u) && (o->release_wait == 0u) &&
                           (o->acc_fault == 0u) && (o->override == 0u));
    uint32_t faults = 0u;
    const uint16_t acc = vcu_safety_rx(&c->s, c->cal, in, &faults);
    vcu_outputs_t cmd = *proposal;
    cmd.fault_flags |= (uint32_t)(~(uint32_t)in->valid & VCU_SRC_ALL) | faults;
    v.prop = cmd;
    vcu_safety_tx(&c->s, c->cal, in, &cmd);
    if (c->trace != 0u) {
        trace_step(c, in, &v.prop, &cmd, acc);
    }
    v.in = *in;
    v.cmd = cmd;
    v.acc = acc;
    v.rx_faults = faults;
    tamper(c, &v);
    check_rx(c, &v);
    check_safe_and_driver(c, &v);
    check_brake(c, &v);
    check_engine(c, &v);
    check_limits(c, &v);
    check_battery(c, &v);
    check_rate_and_take(c, &v);
    /* After the checks: a safe stop (proposed, or the layer's torque monitoring) needs
     * the driver's release too; the rest of the model follows the real command. */
    if (((proposal->fault_flags & VCU_F_SAFE_STOP) != 0u) || ((cmd.fault_flags & VCU_F_TORQUE_MON) != 0u)) {
        o->release_wait = 1u;
    }
    if ((cmd.fault_flags & VCU_F_TORQUE_MON) != 0u) {
        o->tmon_seen = 1u;
    }
    o->prev_clutch = cmd.clutch_closed;
    o->prev_drive_dNm = imax(wheel_dNm(&cmd), 0);
    c->last = cmd;
    c->step++;
}

void fs_open(fs_ctx_t *c, const vcu_calib_t *cal)
{
    const uint32_t tamper_keep = c->tamper;
    memset(c, 0, sizeof *c);
    c->tamper = tamper_keep;
    c->cal = (cal != NULL) ? cal : vcu_calib_defaults();
    c->abort_on_violation = 1u;
    vcu_safety_init(&c->s);
    c->o.release_wait = 1u; /* after init: no drive until a release */
}

void fs_run(fs_ctx_t *c, const uint8_t *data, size_t size)
{
    reader_t r = {data, size, 0u};
    spec_calib(c, c->cal);
    const uint8_t header = u8(&r);
    vcu_inputs_t in;
    vcu_outputs_t p;
    if ((header & 0x0Fu) != 0x0Fu) {
        /* The implicit first step: the first step's inputs with every source fresh and
         * both pedals released, no proposal; the layer then allows drive at once. */
        reader_t first = r;
        decode_step(&first, &c->last, &in, &p);
        in.valid = VCU_SRC_ALL;
        in.acc_pedal_pml = 0u;
        in.brk_pedal_pml = 0u;
        memset(&p, 0, sizeof p);
        run_step(c, &in, &p);
    }
    while ((r.i < r.n) && (c->step < FS_MAX_STEPS)) {
        decode_step(&r, &c->last, &in, &p);
        run_step(c, &in, &p);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static fs_ctx_t c;
    static int trace = -1;
    if (trace < 0) {
        const char *t = getenv("FUZZ_TRACE");
        trace = ((t != NULL) && (t[0] == '1')) ? 1 : 0;
    }
    c.tamper = 0u;
    fs_open(&c, NULL);
    c.trace = (uint8_t)trace;
    fs_run(&c, data, size);
    return 0;
}
