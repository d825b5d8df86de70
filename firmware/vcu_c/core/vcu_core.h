/* PHSB vehicle controller: the portable core's public API.
 *
 * Two ways in, one set of rules:
 *  - signal level: vcu_step() takes plain inputs and gives commands, every 10 ms;
 *  - frame level:  vcu_rx_frame() for each received frame, vcu_task_10ms() once per
 *    10 ms, then vcu_tx_pop() until it returns 0 to collect the frames to send.
 * The frame level decodes, supervises (timeouts, alive counters, checksums) and then
 * calls the same vcu_step(). The core calls nothing of the OS and allocates nothing:
 * the caller owns the vcu_t.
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
    VCU_SRC_PEDAL = 1u << 0,
    VCU_SRC_SPEED = 1u << 1,
    VCU_SRC_TM = 1u << 2,
    VCU_SRC_TM_LIM = 1u << 3,
    VCU_SRC_ISG = 1u << 4,
    VCU_SRC_ISG_LIM = 1u << 5,
    VCU_SRC_ENG = 1u << 6,
    VCU_SRC_BMS = 1u << 7,
    VCU_SRC_BMS_LIM = 1u << 8,
    VCU_SRC_ALL = 0x1FFu
};

/* Fault flags (docs/faults.md): bits 0-8 mirror the lost sources, then the
 * plausibility faults. */
enum {
    VCU_F_PEDAL_BOTH = 1u << 9,
    VCU_F_SOC_JUMP = 1u << 10,
    VCU_F_SPEED_IMPLAUSIBLE = 1u << 11,
    VCU_F_SIGNAL_RANGE = 1u << 12,
    VCU_F_SAFE_STOP = 1u << 15
};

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
} vcu_inputs_t;

typedef struct {
    int16_t tm_trq_dNm; /* signed at the shaft: motoring > 0 */
    int16_t isg_trq_dNm;
    int16_t eng_trq_dNm;      /* >= 0 */
    uint16_t eng_spd_req_rpm; /* APU speed set-point (series mode), else 0 */
    uint16_t brk_fric_daNm;   /* friction brake, total wheel torque */
    uint8_t eng_on;
    uint8_t clutch_closed;
    uint8_t energy_mode; /* vcu_energy_mode_t */
    uint8_t work_mode;   /* vcu_work_mode_t */
    uint8_t series_sub;  /* vcu_series_sub_t */
    uint16_t fault_flags;
    uint16_t soc_used_c01pct; /* the SoC the rules used */
    int32_t td_dNm;           /* driver demand at the drive shaft */
} vcu_outputs_t;

/* Supervision state of one received message. */
typedef struct {
    uint16_t age_ms; /* since the last good frame (saturating) */
    uint8_t last_counter;
    uint8_t bad_run; /* consecutive bad frames */
    uint8_t seen;
} vcu_rx_slot_t;

typedef struct {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} vcu_frame_t;

#define VCU_TX_QUEUE_LEN 4u

typedef struct {
    const vcu_calib_t *cal;
    /* rule state */
    uint8_t energy_mode;
    uint8_t clutch_closed;
    uint8_t brake_override; /* both pedals: accelerator ignored until released */
    int32_t td_prev_dNm;
    uint16_t soc_accepted_c01pct;
    uint8_t soc_have;
    uint8_t soc_jump_run;
    uint16_t soc_jump_candidate_c01pct;
    uint8_t spd_implaus_run;
    uint16_t brk_held_pml; /* last valid brake pedal (pedal-loss reaction) */
    /* frame level */
    vcu_inputs_t rx_in; /* last decoded input values */
    vcu_rx_slot_t rx[PHSB_MSG_COUNT];
    uint32_t rx_unknown_frames;
    uint32_t rx_bad_length_frames;
    uint32_t rx_bad_e2e_frames;
    uint32_t time_ms;
    uint8_t tx_counter[PHSB_MSG_COUNT];
    vcu_frame_t tx[VCU_TX_QUEUE_LEN];
    uint8_t tx_len;
    uint8_t tx_next;
    vcu_outputs_t last_out;
} vcu_t;

/* cal may be NULL for vcu_calib_default. */
void vcu_init(vcu_t *v, const vcu_calib_t *cal);

/* Signal level: one 10 ms step of the rules. */
void vcu_step(vcu_t *v, const vcu_inputs_t *in, vcu_outputs_t *out);

/* Frame level. Frames of unknown identifier or wrong length are counted and dropped. */
void vcu_rx_frame(vcu_t *v, uint32_t id, const uint8_t *data, uint8_t dlc);
void vcu_task_10ms(vcu_t *v);
uint8_t vcu_tx_pop(vcu_t *v, vcu_frame_t *frame);
/* Batch forms, for ports (and bindings) that move frames in blocks: hand in n frames;
 * collect up to max frames to send, returning how many. */
void vcu_rx_frames(vcu_t *v, const vcu_frame_t *frames, uint32_t n);
uint32_t vcu_tx_frames(vcu_t *v, vcu_frame_t *out, uint32_t max);

typedef struct {
    uint32_t unknown_id; /* frames of an identifier the VCU does not receive */
    uint32_t bad_length; /* frames of a known identifier with the wrong length */
    uint32_t bad_e2e;    /* checksum or alive-counter failures */
} vcu_rx_stats_t;

void vcu_rx_stats(const vcu_t *v, vcu_rx_stats_t *stats);
/* The identifiers the controller receives, for the port's acceptance filters;
 * returns how many (at most max are written). */
uint32_t vcu_rx_ids(uint16_t *ids, uint32_t max);
/* The commands of the last step (either API). */
void vcu_last_outputs(const vcu_t *v, vcu_outputs_t *out);

/* For bindings: sizes to check a foreign mirror of the structs against. */
uint32_t vcu_sizeof_ctx(void);
uint32_t vcu_sizeof_inputs(void);
uint32_t vcu_sizeof_outputs(void);
uint32_t vcu_sizeof_calib(void);
const vcu_calib_t *vcu_calib_defaults(void);

#endif /* VCU_CORE_H */
