/* Calibration: every threshold, margin and constant of the strategy in one structure.
 * docs/calibration.md documents each entry with its unit and default; a test checks
 * that the two agree.
 */
#ifndef VCU_CALIB_H
#define VCU_CALIB_H

#include <stdint.h>

/* Error codes of the public functions (negative; VCU_OK is 0). */
#define VCU_OK           0
#define VCU_ERR_ARG      (-1) /* a NULL pointer or an argument out of range */
#define VCU_ERR_CALIB    (-2) /* the calibration breaks a rule of vcu_calib_check */
#define VCU_ERR_STATE    (-3) /* the context was not initialised successfully */
#define VCU_ERR_REJECTED (-4) /* a received frame was dropped (vcu_rx_frame) */

/* An opened clutch closes again only this far below eng_spd_max_rpm (vcu_energy.c); the
 * calibration check keeps a closing window at least this wide above the speeds that
 * closing needs. */
#define VCU_CLUTCH_RECLOSE_BAND_RPM 100

typedef struct {
    /* Energy modes (paper 4, Fig. 6) */
    uint16_t soc_cd_c01pct;        /* EV while SoC > this */
    uint16_t soc_cs_c01pct;        /* CS below this */
    uint16_t soc_cs_margin_c01pct; /* o: CS -> CD only above soc_cs + o */

    /* Clutch / low-high speed (Table 2 and 4.2-4.3) */
    uint16_t v_clutch_on_c01kmh;        /* close (high-speed modes) at or above */
    uint16_t v_clutch_off_c01kmh;       /* open below (hysteresis) */
    uint16_t v_clutch_regen_min_c01kmh; /* high-speed regen keeps it closed down to this */
    int16_t eng_spd_min_rpm;            /* engine usable on the shaft from ... */
    int16_t eng_spd_max_rpm;            /* ... to (clutch opens above) */

    /* Driver demand (paper eq. 4) */
    int16_t brk_trq_max_Nm;       /* shaft-equivalent brake torque at full pedal */
    uint16_t pedal_deadband_pml;  /* pedal readings at or below count as released */
    int16_t td_slew_dNm_per_step; /* demand filter: largest change per 10 ms step */

    /* Regenerative braking (principle 4) */
    uint16_t regen_v_min_c01kmh;         /* no regen below */
    uint16_t regen_v_full_c01kmh;        /* full regen from (linear fade between) */
    uint16_t regen_pedal_fade_start_pml; /* strong braking: regen fades from ... */
    uint16_t regen_pedal_fade_end_pml;   /* ... to zero here (braking stability) */
    int16_t regen_trq_max_dNm;           /* cap on drive-motor regen torque */

    /* APU (series mode, 4.3) */
    uint16_t apu_pwr_min_hW;   /* APU lower limit (electric) */
    uint16_t apu_pwr_max_hW;   /* APU maximum power (electric) */
    uint16_t cs_charge_pwr_hW; /* charge demand in the 29-30 % band, high speed */

    /* Electric power estimate */
    uint8_t eta_elec_pct; /* machine + inverter efficiency used for BMS limits */
    uint16_t aux_pwr_hW;  /* auxiliary load reserved from the discharge limit */

    /* Input supervision (docs/faults.md) */
    uint8_t rx_timeout_cycles;       /* frame missing for this many cycle times -> lost */
    uint8_t e2e_max_counter_step;    /* alive counter may advance 1..this */
    uint8_t e2e_fault_frames;        /* consecutive bad frames -> source lost */
    uint16_t pedal_both_pml;         /* both pedals above this -> brake override */
    uint16_t soc_jump_max_c01pct;    /* larger frame-to-frame SoC change is rejected */
    uint8_t soc_jump_confirm_frames; /* a jump confirmed this many frames is accepted */
    uint16_t spd_plaus_c01kmh;       /* |wheel speed - motor speed| above this ... */
    uint8_t spd_plaus_steps;         /* ... for this many steps -> implausible */
    uint16_t charge_spd_max_c01kmh;  /* a charge event counts only below this speed */

    /* Safety layer (docs/safety.md) */
    int16_t regen_spd_min_rpm;           /* negative motor torque only above this shaft speed */
    int16_t clutch_hold_min_rpm;         /* a closed clutch opens below this shaft speed */
    uint16_t eng_spd_plaus_rpm;          /* clutch closed: |engine - shaft speed| above this ... */
    uint8_t eng_spd_plaus_steps;         /* ... for this many steps -> implausible */
    int16_t drive_rate_max_dNm_per_step; /* largest increase of drive torque per step */
    uint16_t trq_mon_tol_dNm;            /* torque monitoring: tolerance, absolute ... */
    uint8_t trq_mon_tol_pct;             /* ... plus this share of the command */
    uint8_t trq_mon_steps;               /* deviation for this many steps -> fault */
    uint16_t bms_pwr_tol_hW;             /* electric power may exceed the BMS limits by this ... */
    uint8_t bms_pwr_tol_pct;             /* ... plus this share of the machines' power */
} vcu_calib_t;

extern const vcu_calib_t vcu_calib_default;

/* VCU_OK when every field is in its range and the fields agree with each other
 * (docs/calibration.md); VCU_ERR_CALIB otherwise, VCU_ERR_ARG for NULL. */
int32_t vcu_calib_check(const vcu_calib_t *cal);
/* The first rule a calibration breaks, for the port's message; "" when none. */
const char *vcu_calib_problem(const vcu_calib_t *cal);

#endif /* VCU_CALIB_H */
