/* Fuzzing harness (c) for the safety layer on its own: arbitrary proposals.
 *
 * fuzz_frames and fuzz_calib drive the real strategy, so the layer only ever judges the
 * proposals that strategy makes. Here the input bytes are a sequence of steps, each an
 * (inputs, proposal) pair: vcu_safety_rx() on the inputs, then vcu_safety_tx() on the
 * proposal, on one vcu_safety_t with the default calibration, as vcu_step() calls them.
 * After every step an oracle checks the final command. The oracle is written from
 * docs/safety.md, not from vcu_safety.c: its own driver model (release latch, range
 * fault, both-pedals override, held brake), its own thresholds (the documented defaults,
 * compared once with the calibration the layer gets) and its own statement of R1-R8,
 * safe stop and "the layer only takes torque away". README.md gives the byte format.
 */
#ifndef FUZZ_SAFETY_H
#define FUZZ_SAFETY_H

#include <stddef.h>
#include <stdint.h>

#include "vcu_core.h"

#define FS_STEP_LEN  23u  /* bytes per step (README.md) */
#define FS_MAX_STEPS 128u /* steps per input, the implicit first one included */

/* The oracle's checks; each has a name and a rule for FUZZ_WAIVE / FUZZ_ONLY. */
typedef enum {
    FS_C_CALIB = 0, /* the layer's calibration differs from the documented defaults */
    FS_C_RX_ACC,    /* rx hook: accelerator handed on while drive is inhibited, or withheld */
    FS_C_RX_FLAGS,  /* rx hook: ACC_RANGE / PEDAL_BOTH flags */
    FS_C_R5,        /* drive torque while drive is inhibited */
    FS_C_R1_TM,     /* braking: drive motor > 0 */
    FS_C_R1_APU,    /* braking, clutch closed: engine != 0 or ISG > 0 */
    FS_C_R2,        /* friction brake below pedal demand minus regeneration */
    FS_C_R3,        /* regeneration without forward speed */
    FS_C_R4_CLOSE,  /* clutch closing below the engine's minimum speed */
    FS_C_R4_HOLD,   /* clutch held below the hold speed */
    FS_C_R4_FUEL,   /* engine torque without a confirmed engine speed */
    FS_C_R4_SIDE,   /* engine side lost: engine, ISG off, clutch open */
    FS_C_R4_APU,    /* clutch open: the engine gives no more than the ISG absorbs */
    FS_C_R4B,       /* ENG_SPEED_IMPLAUSIBLE: engine off, clutch open */
    FS_C_R6_TM,     /* drive motor outside its limits or torque curve */
    FS_C_R6_ISG,    /* ISG outside its limits */
    FS_C_R6_ENG,    /* engine outside [0, full load] */
    FS_C_R7_DIS,    /* electric power beyond the discharge limit */
    FS_C_R7_CHG,    /* electric power beyond the charge limit */
    FS_C_R8,        /* torque at the wheels rose faster than the rate */
    FS_C_TAKE_TRQ,  /* a machine torque changed sign or grew */
    FS_C_TAKE_CMD,  /* engine speed request, engine on or clutch raised; friction lowered */
    FS_C_SAFE,      /* safe stop: every torque 0, engine off, clutch open, SAFE_STOP */
    FS_C_COUNT
} fs_check_t;

/* The oracle's own driver model (docs/safety.md R1, R5). */
typedef struct {
    uint16_t brk_held_pml;  /* the last fresh brake value (held while the pedal frame is lost) */
    uint8_t release_wait;   /* no drive until a fresh frame shows the accelerator released */
    uint8_t acc_fault;      /* accelerator seen > 100 %: counts as 0 until back and released */
    uint8_t override;       /* both pedals: brake, until the accelerator is released */
    uint8_t prev_clutch;    /* final clutch command of the previous step */
    uint8_t tmon_seen;      /* the layer has reported TORQUE_MON in this input */
    int32_t prev_drive_dNm; /* final torque at the wheels of the previous step, >= 0 */
} fs_oracle_t;

typedef struct {
    vcu_safety_t s;
    const vcu_calib_t *cal;
    fs_oracle_t o;
    vcu_outputs_t last; /* final command of the previous step (the actuals follow it) */
    uint32_t step;
    uint32_t tamper; /* self-test: 0, or 1 + the fs_check_t whose check is to be shown firing */
    uint8_t abort_on_violation;
    uint8_t verbose;
    uint8_t trace;  /* print every step (FUZZ_TRACE=1 for the replay binary) */
    uint32_t found; /* fs_check_t bits seen */
    uint32_t count[FS_C_COUNT];
} fs_ctx_t;

/* A fresh layer and oracle on calibration cal (NULL: vcu_calib_defaults()). */
void fs_open(fs_ctx_t *c, const vcu_calib_t *cal);
/* Decode and run one input (README.md), checking every step. */
void fs_run(fs_ctx_t *c, const uint8_t *data, size_t size);
const char *fs_check_name(uint32_t check);

#endif /* FUZZ_SAFETY_H */
