/* Internal: the strategy's rules as small pure functions (paper section 4). */
#ifndef VCU_RULES_H
#define VCU_RULES_H

#include <stdint.h>

#include "vcu_calib.h"

/* Energy mode for a SoC at the start of a trip or after a plug-in charge. */
uint8_t vcu_energy_initial(uint16_t soc_c01pct, const vcu_calib_t *cal);

/* One step of Fig. 6: EV -> CD irreversible, CD <-> CS with the margin o. */
uint8_t vcu_energy_next(uint8_t mode, uint16_t soc_c01pct, uint8_t charge_event, const vcu_calib_t *cal);

/* Clutch by vehicle speed with hysteresis; kept closed in high-speed regen. */
uint8_t vcu_clutch_next(uint8_t closed, uint8_t engine_allowed, uint16_t v_c01kmh, int32_t shaft_rpm,
                        uint8_t braking, const vcu_calib_t *cal);

/* Driver demand at the drive shaft from the pedals (paper eq. 4), before slew. */
int32_t vcu_demand_dNm(uint16_t acc_pml, uint16_t brk_pml, int32_t shaft_rpm, const vcu_calib_t *cal);

typedef struct {
    uint8_t energy_mode;
    uint8_t clutch_closed;
    uint8_t engine_allowed; /* engine and ISG healthy */
    uint16_t soc_c01pct;
    int32_t td_dNm;
    int32_t shaft_rpm; /* drive motor speed (= engine speed when clutched) */
    int32_t eng_rpm;   /* engine speed the ECU reports */
    uint16_t v_c01kmh;
    uint16_t brk_pml;
    int32_t tm_mot_max_dNm; /* reported capability (magnitudes) */
    int32_t tm_gen_max_dNm;
    int32_t isg_mot_max_dNm;
    int32_t isg_gen_max_dNm;
    int32_t p_dis_max_W; /* battery power available to the machines */
    int32_t p_chg_max_W;
    int32_t regen_act_dNm; /* regenerative torque the machines report delivering, at the shaft (>= 0) */
} vcu_split_in_t;

typedef struct {
    int32_t tm_dNm;
    int32_t isg_dNm;
    int32_t eng_dNm;
    int32_t brk_fric_shaft_dNm; /* friction braking, shaft-equivalent (>= 0) */
    int32_t apu_spd_rpm;
    uint8_t eng_on;
    uint8_t work_mode;
    uint8_t series_sub;
} vcu_split_t;

/* The torque split: work mode and every machine's torque within its curve and the
 * battery's power limits, meeting the demand where they allow. */
void vcu_split(const vcu_split_in_t *in, const vcu_calib_t *cal, vcu_split_t *out);

#endif /* VCU_RULES_H */
