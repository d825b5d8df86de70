/* PHSB vehicle controller: the portable core's public API.
 *
 * Two ways in, one set of rules:
 *  - signal level: vcu_step() takes plain inputs and gives commands, every 10 ms;
 *  - frame level:  vcu_rx_frame() for each received frame, vcu_task_10ms() once per
 *    10 ms, then vcu_tx_pop() until it returns 0 to collect the frames to send.
 * The frame level decodes, supervises (timeouts, alive counters, checksums) and then
 * calls the same vcu_step(). Every command the strategy proposes passes the safety
 * layer (vcu_safety.h, docs/safety.md) before it leaves vcu_step(). The core calls
 * nothing of the OS and allocates nothing: the caller owns the vcu_t.
 *
 * Functions that can fail return VCU_OK (0), or a count (>= 0) for those that count,
 * or a negative VCU_ERR_* code (vcu_calib.h), as libcanard does. vcu_init() is the
 * first call on a context; a context whose vcu_init() failed, or zeroed memory never
 * initialised, refuses every call that takes it with VCU_ERR_STATE and writes nothing
 * (memory never written at all may hold anything: that is not detectable).
 */
#ifndef VCU_CORE_H
#define VCU_CORE_H

#include <stdint.h>

#include "gen/phsb_can.h"
#include "vcu_calib.h"

#define VCU_STEP_MS 10u

typedef enum { VCU_EM_EV = 0, VCU_EM_CD = 1, VCU_EM_CS = 2 } vcu_energy_mode_t;

/* Table 2's seven work modes, plus SAFE (fault reaction) and FRICTION_BRAKE
 * (braking with no regenerative torque, e.g. in EV). */
typedef enum {
    VCU_WM_SAFE = 0,
    VCU_WM_PURE_ELECTRIC = 1,
    VCU_WM_REGEN_LOW = 2,
    VCU_WM_SERIES = 3,
    VCU_WM_REGEN_HIGH = 4,
    VCU_WM_ENGINE_DIRECT = 5,
    VCU_WM_ENGINE_DIRECT_CHARGE = 6,
    VCU_WM_PARALLEL = 7,
    VCU_WM_FRICTION_BRAKE = 8
} vcu_work_mode_t;

typedef enum {
    VCU_SS_NONE = 0,
    VCU_SS_APU_DIRECT = 1,   /* APU power = demand */
    VCU_SS_APU_CHARGE = 2,   /* APU power > demand, surplus charges */
    VCU_SS_APU_PLUS_BATT = 3 /* APU at maximum, battery adds */
} vcu_series_sub_t;

/* Input sources; a set bit in vcu_inputs_t.valid says the source is fresh. */
enum {
    VCU_SRC_PEDAL = 0x001u,
    VCU_SRC_SPEED = 0x002u,
    VCU_SRC_TM = 0x004u,
    VCU_SRC_TM_LIM = 0x008u,
    VCU_SRC_ISG = 0x010u,
    VCU_SRC_ISG_LIM = 0x020u,
    VCU_SRC_ENG = 0x040u,
    VCU_SRC_BMS = 0x080u,
    VCU_SRC_BMS_LIM = 0x100u,
    VCU_SRC_ALL = 0x1FFu
};

/* Fault flags (docs/faults.md, docs/safety.md): bits 0-8 mirror the lost sources,
 * then the plausibility faults and the safety layer's states. */
#define VCU_F_PEDAL_BOTH            ((uint32_t)1u << 9)
#define VCU_F_SOC_JUMP              ((uint32_t)1u << 10)
#define VCU_F_SPEED_IMPLAUSIBLE     ((uint32_t)1u << 11)
#define VCU_F_SIGNAL_RANGE          ((uint32_t)1u << 12)
#define VCU_F_TORQUE_MON            ((uint32_t)1u << 13) /* an actual torque does not follow its command */
#define VCU_F_ENG_SPEED_IMPLAUSIBLE ((uint32_t)1u << 14) /* clutch closed, engine and shaft speed differ */
#define VCU_F_SAFE_STOP             ((uint32_t)1u << 15)
#define VCU_F_ACC_RANGE             ((uint32_t)1u << 16) /* accelerator out of range: 0 until released */
#define VCU_F_DRIVER_RELEASE        ((uint32_t)1u << 17) /* drive torque waits for a released accelerator */
#define VCU_F_SAFETY_CLAMP          ((uint32_t)1u << 18) /* the safety layer changed a command this step */

typedef struct {
    uint16_t valid;         /* VCU_SRC_* bits */
    uint16_t acc_pedal_pml; /* 0..1000 */
    uint16_t brk_pedal_pml; /* 0..1000 */
    uint8_t charge_event;   /* 1: a plug-in charge took place */
    uint16_t veh_spd_c01kmh;
    int16_t tm_spd_rpm;
    int16_t eng_spd_rpm;
    uint16_t tm_trq_mot_max_dNm; /* drive motor capability now (magnitudes) */
    uint16_t tm_trq_gen_max_dNm;
    uint16_t isg_trq_mot_max_dNm;
    uint16_t isg_trq_gen_max_dNm;
    uint16_t soc_c01pct;
    uint16_t p_dis_max_hW; /* BMS power limits (magnitudes) */
    uint16_t p_chg_max_hW;
    int16_t tm_trq_act_dNm; /* actual torques reported by the machines (torque monitoring) */
    int16_t isg_trq_act_dNm;
    int16_t eng_trq_act_dNm;
} vcu_inputs_t;

typedef struct {
    int16_t tm_trq_dNm; /* signed at the shaft: motoring > 0 */
    int16_t isg_trq_dNm;
    int16_t eng_trq_dNm;      /* >= 0 */
    uint16_t eng_spd_req_rpm; /* APU speed set-point (series mode), else 0 */
    uint16_t brk_fric_daNm;   /* friction brake, total wheel torque */
    uint8_t eng_on;
    uint8_t clutch_closed;
    uint8_t energy_mode;      /* vcu_energy_mode_t */
    uint8_t work_mode;        /* vcu_work_mode_t */
    uint8_t series_sub;       /* vcu_series_sub_t */
    uint32_t fault_flags;     /* VCU_SRC_* (lost) and VCU_F_* bits */
    uint16_t soc_used_c01pct; /* the SoC the rules used */
    int32_t td_dNm;           /* driver demand at the drive shaft */
} vcu_outputs_t;

/* Supervision state of one received message. */
typedef struct {
    uint16_t age_ms;   /* since the last good frame (saturating) */
    uint16_t quiet_ms; /* tasks run since the last authentic frame, good or not, in ms (saturating) */
    uint8_t last_counter;
    uint8_t bad_run;  /* consecutive bad frames */
    uint8_t seq_wait; /* in-sequence frames still needed after a counter jump */
    uint8_t seen;
} vcu_rx_slot_t;

typedef struct {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} vcu_frame_t;

#define VCU_TX_QUEUE_LEN 4u

/* The safety layer's state (vcu_safety.c). */
#define VCU_SAFETY_RULES 9u

typedef struct {
    uint8_t acc_fault;    /* accelerator seen out of range, not yet back and released */
    uint8_t release_wait; /* no drive torque until the accelerator is seen released */
    uint8_t brake_override;
    uint8_t clutch_prev; /* the clutch command let through last step */
    uint16_t brk_held_pml;
    int32_t drive_prev_dNm; /* drive torque let through last step (>= 0) */
    int16_t tm_hist_dNm[3]; /* commands let through, newest first (torque monitoring) */
    int16_t isg_hist_dNm[3];
    int16_t eng_hist_dNm[3];
    uint8_t trq_mon_run[3];    /* up/down counters: drive motor, ISG, engine */
    uint8_t trq_fault;         /* torque monitoring fault latched */
    uint8_t trq_fault_pressed; /* accelerator pressed since the fault: its release clears */
    uint8_t clutch_steps;      /* steps the clutch has been closed (speed cross-check) */
    uint8_t eng_spd_run;
    uint8_t eng_spd_fault;
    uint8_t eng_spd_fault_pressed;   /* as trq_fault_pressed, for the speed cross-check */
    uint32_t hits[VCU_SAFETY_RULES]; /* how often each rule changed a command */
} vcu_safety_t;

/* The controller's whole state; the caller owns it (static on an MCU, no heap).
 * vcu_init() must run before any other call: it clears the context, copies the
 * calibration into it and checks that copy. The core then reads only its own copy, never
 * the caller's struct again, so a later write there (a RAM calibration, an XCP or UDS
 * write, a stray pointer) changes nothing; a new calibration must go through vcu_init()
 * and its check (a reset: the rule state starts again). A refused context (cal_ok 0)
 * refuses every call with VCU_ERR_STATE; that is detectable after a failed vcu_init()
 * and on zeroed memory (a static vcu_t before init), not on memory never initialised. */
typedef struct {
    uint8_t cal_ok;  /* 1: vcu_init accepted cal; 0: refused or not initialised */
    vcu_calib_t cal; /* the checked calibration, by value: the only one the core reads */
    /* rule state */
    uint8_t energy_mode;
    uint8_t clutch_closed;
    uint8_t charge_prev; /* charge_event of the last fresh pedal frame (edge detection) */
    int32_t td_prev_dNm;
    uint16_t soc_accepted_c01pct;
    uint8_t soc_have;
    uint8_t soc_jump_run;
    uint16_t soc_jump_candidate_c01pct;
    uint8_t spd_implaus_run; /* up/down counter */
    uint8_t spd_implaus;
    uint16_t brk_held_pml; /* last valid brake pedal (pedal-loss reaction) */
    vcu_safety_t safety;
    /* frame level */
    vcu_inputs_t rx_in; /* last decoded input values */
    vcu_rx_slot_t rx[PHSB_MSG_COUNT];
    uint32_t rx_unknown_frames;
    uint32_t rx_bad_length_frames;
    uint32_t rx_bad_e2e_frames;
    uint32_t status_phase_ms; /* 0 .. the VCU_Status cycle - 10: status goes out at 0 */
    uint8_t tx_counter[PHSB_MSG_COUNT];
    vcu_frame_t tx[VCU_TX_QUEUE_LEN];
    uint8_t tx_len;
    uint8_t tx_next;
    vcu_outputs_t last_out;
} vcu_t;

/* cal may be NULL for vcu_calib_default. The calibration is copied into the context
 * and the copy checked: a calibration that fails vcu_calib_check() is refused
 * (VCU_ERR_CALIB) and the context stays unusable (cleared, cal_ok 0): the port reports it
 * and does not start. The caller's struct may change or go away afterwards. After init
 * (also a reset mid-drive) no drive torque is given until the accelerator has been seen
 * released. */
int32_t vcu_init(vcu_t *v, const vcu_calib_t *cal);

/* Signal level: one 10 ms step of the rules and the safety layer. */
int32_t vcu_step(vcu_t *v, const vcu_inputs_t *in, vcu_outputs_t *out);

/* Frame level. Frames of unknown identifier, wrong length or failing the alive
 * counter / checksum check are counted and dropped (VCU_ERR_REJECTED). Dropped too, not
 * counted: a sender's first authentic frame after vcu_init or after a silence longer
 * than its timeout (the counter's reference; the next one in sequence is taken), and
 * after an alive counter that jumped ahead, the frames in sequence that follow until
 * the 16 - e2e_max_counter_step-th (docs/faults.md). */
int32_t vcu_rx_frame(vcu_t *v, uint32_t id, const uint8_t *data, uint8_t dlc);
int32_t vcu_task_10ms(vcu_t *v);
/* The port missed this many 10 ms periods (an overrun): the receive supervision ages
 * by them, so timeouts keep counting in time rather than in tasks run. A sender's
 * silence (after which its next frame is only a reference) counts tasks run: the
 * frames that queued during the overrun are in sequence. */
int32_t vcu_tick_missed(vcu_t *v, uint32_t periods);
/* 1 and a frame to send, 0 when the queue is empty, < 0 on error (VCU_ERR_STATE: not
 * initialised, so a loop `while (vcu_tx_pop(..) == 1)` ends on it too). */
int32_t vcu_tx_pop(vcu_t *v, vcu_frame_t *frame);
/* Batch forms, for ports (and bindings) that move frames in blocks: hand in n frames
 * (returns how many were accepted, or < 0); collect up to max frames to send
 * (returns how many, or < 0). */
int32_t vcu_rx_frames(vcu_t *v, const vcu_frame_t *frames, uint32_t n);
int32_t vcu_tx_frames(vcu_t *v, vcu_frame_t *out, uint32_t max);

typedef struct {
    uint32_t unknown_id; /* frames of an identifier the VCU does not receive */
    uint32_t bad_length; /* frames of a known identifier with the wrong length */
    uint32_t bad_e2e;    /* checksum or alive-counter failures */
} vcu_rx_stats_t;

int32_t vcu_rx_stats(const vcu_t *v, vcu_rx_stats_t *stats);
/* The identifiers the controller receives, for the port's acceptance filters;
 * returns how many (at most max are written; 0 for NULL). It takes no context. */
uint32_t vcu_rx_ids(uint16_t *ids, uint32_t max);
/* The commands of the last step (either API). */
int32_t vcu_last_outputs(const vcu_t *v, vcu_outputs_t *out);
/* How often each safety rule (docs/safety.md, R1..R8) changed a command; n entries
 * at most; returns how many were written, or < 0 (nothing written). */
int32_t vcu_safety_hits(const vcu_t *v, uint32_t *hits, uint32_t n);

/* For bindings: sizes to check a foreign mirror of the structs against. */
uint32_t vcu_sizeof_ctx(void);
uint32_t vcu_sizeof_inputs(void);
uint32_t vcu_sizeof_outputs(void);
uint32_t vcu_sizeof_calib(void);
const vcu_calib_t *vcu_calib_defaults(void);

#endif /* VCU_CORE_H */
