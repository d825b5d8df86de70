/* Fuzzing harness for the VCU core: the harness's own model of the inputs, its own
 * statement of the safety rules, and the interpreter of a fuzz input as a sequence of
 * operations (README.md in this folder gives the byte format).
 *
 * Why a model of its own: the rules are checked against what the harness itself
 * believes the controller has received (frames accepted or rejected by the receive
 * supervision of docs/faults.md, the values decoded from them, which sources are
 * fresh), never against the core's safety layer. The core's own view (vcu_t.rx_in and
 * the lost-source bits of fault_flags) is compared with the model, so a supervision
 * defect shows up as a mismatch rather than being inherited by the checks.
 */
#ifndef FUZZ_VCU_H
#define FUZZ_VCU_H

#include <stddef.h>
#include <stdint.h>

#include "vcu_core.h"

#define FZ_RX_COUNT    9u    /* the messages the VCU receives */
#define FZ_SEL_COUNT   16u   /* frame selectors of the input format */
#define FZ_TASK_BUDGET 1000u /* tasks per input (10 s of driving): keeps an execution short */

/* What a check found (bits of fz_ctx_t.found). */
enum {
    FZ_V_R1 = 1u << 0,          /* brake priority */
    FZ_V_R2 = 1u << 1,          /* friction brake covers the pedal demand */
    FZ_V_R3 = 1u << 2,          /* regenerative torque only while rolling forward */
    FZ_V_R4 = 1u << 3,          /* clutch and engine speed */
    FZ_V_R5 = 1u << 4,          /* recovery needs the driver; accelerator range */
    FZ_V_R6 = 1u << 5,          /* machine limits */
    FZ_V_R7 = 1u << 6,          /* BMS power limits */
    FZ_V_R8 = 1u << 7,          /* drive torque rate */
    FZ_V_SAFE = 1u << 8,        /* safe stop */
    FZ_V_SUPERVISION = 1u << 9, /* the core's input image or valid mask differs from the model */
    FZ_V_TX = 1u << 10,         /* the frames sent disagree with the outputs or their seal */
    FZ_V_API = 1u << 11         /* a public function returned what its contract does not allow */
};
#define FZ_V_COUNT 12u

/* Deliberate faults for the self-test (fuzz_selftest.c): each makes the checked copy
 * of the outputs, or the checker's view, wrong in the way one rule forbids. */
typedef enum {
    FZ_T_NONE = 0,
    FZ_T_R1,
    FZ_T_R2,
    FZ_T_R3,
    FZ_T_R4,
    FZ_T_R5,
    FZ_T_R6,
    FZ_T_R7,
    FZ_T_R8,
    FZ_T_SAFE,
    FZ_T_SUPERVISION,
    FZ_T_TX,
    FZ_T_COUNT
} fz_tamper_t;

/* The model's record of one received message. */
typedef struct {
    uint8_t seen;
    uint8_t have_ref;      /* an authentic frame came since the (model's) reset */
    uint64_t last_auth_ms; /* clock_ms of the last authentic frame */
    uint8_t last_counter;
    uint8_t need; /* in-sequence frames still needed before the source is trusted */
    uint8_t bad_run;
    uint16_t age_ms;
    uint8_t have_payload; /* a frame of the right length was given (HOLD repeats it) */
    uint8_t payload[8];
} fz_slot_t;

typedef struct {
    const vcu_calib_t *cal;
    fz_slot_t slot[FZ_RX_COUNT];
    vcu_inputs_t img; /* decoded values; .valid is the model's mask */
    uint32_t time_ms;
    uint64_t clock_ms; /* 10 ms per task run (missed periods not), for the senders' silences */
    uint32_t tasks;
    /* driver-facing state, as the rules define it */
    uint16_t brk_held_pml;
    uint8_t override;  /* both pedals: held until the accelerator is released */
    uint8_t acc_fault; /* accelerator seen > 1000: 0 until released */
    uint8_t release_wait;
    uint8_t prev_clutch;
    int32_t prev_drive_dNm;
    /* frame-level expectations */
    uint8_t seal_counter[FZ_SEL_COUNT];
    uint8_t tx_counter_pt;
    uint8_t tx_counter_aux;
    uint32_t n_unknown;
    uint32_t n_bad_length;
    uint32_t n_bad_e2e;
} fz_model_t;

typedef struct {
    vcu_t v;
    vcu_calib_t cal; /* the calibration under test (the core checks and keeps its own copy) */
    fz_model_t m;
    uint8_t *frame_buf; /* heap block; payloads sit at its end so ASan sees over-reads */
    fz_tamper_t tamper;
    uint8_t abort_on_violation;
    uint8_t verbose;
    uint32_t found; /* FZ_V_* bits seen (self-test) */
    uint32_t found_count[FZ_V_COUNT];
} fz_ctx_t;

/* Set up c with calibration cal (copied), abort_on_violation as for the fuzzers. */
void fz_ctx_open(fz_ctx_t *c, const vcu_calib_t *cal);
void fz_ctx_close(fz_ctx_t *c);
/* vcu_init on the context's calibration and a fresh model; the core's return code. */
int32_t fz_reset(fz_ctx_t *c);
/* Interpret an operation sequence (README.md). */
void fz_run_ops(fz_ctx_t *c, const uint8_t *data, size_t size);
/* A drive with generated, well-formed frames (all sources sealed and in sequence),
 * from a seed: the calibration harness runs it after the operations. */
void fz_generated_drive(fz_ctx_t *c, uint32_t seed, uint32_t tasks);
/* The rule names, for messages. */
const char *fz_violation_name(uint32_t bit_index);

#endif /* FUZZ_VCU_H */
