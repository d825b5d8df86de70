/* The safety layer: a small, separate set of rules that every command passes on its
 * way out of the controller, whatever the strategy proposed (docs/safety.md).
 *
 * Two hooks, in the manner of panda's safety code:
 *  - vcu_safety_rx() sees the decoded inputs before the strategy runs and keeps the
 *    driver-facing state (accelerator faults, brake override, the release latch); it
 *    returns the accelerator reading the strategy may use (0 while drive is inhibited);
 *  - vcu_safety_tx() checks the strategy's proposed commands against the inputs and
 *    clamps them: brake priority, direction, engine speed, machine and battery limits,
 *    drive torque rate, torque monitoring.
 * The rules use only the inputs, the calibration and the layer's own state, never the
 * strategy's internals.
 */
#ifndef VCU_SAFETY_H
#define VCU_SAFETY_H

#include <stdint.h>

#include "vcu_core.h"

/* Rule numbers (vcu_t.safety.hits[], docs/safety.md). */
enum {
    VCU_R_BRAKE_PRIORITY = 0, /* R1: brake pressed: no positive drive torque */
    VCU_R_FRICTION = 1,       /* R2: friction brake covers the pedal demand at once */
    VCU_R_DIRECTION = 2,      /* R3: regenerative torque opposes the rotation */
    VCU_R_ENGINE_SPEED = 3,   /* R4: clutch and engine only above the engine's minimum speed */
    VCU_R_DRIVER = 4,         /* R5: accelerator faults, safe stop, recovery by the driver */
    VCU_R_LIMITS = 5,         /* R6: the machines' reported limits */
    VCU_R_BATTERY = 6,        /* R7: the BMS power limits */
    VCU_R_RATE = 7,           /* R8: drive torque rate */
    VCU_R_FALLBACK = 8        /* the final check failed: the safe command went out instead */
};

void vcu_safety_init(vcu_safety_t *s);
/* For bindings that test the hooks on their own: the state's size. */
uint32_t vcu_sizeof_safety(void);

/* Input hook: updates the layer's state from this step's inputs, adds its flags to
 * *faults, and returns the accelerator (pml) the strategy may act on. */
uint16_t vcu_safety_rx(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, uint32_t *faults);

/* Output hook: enforces the rules on cmd (the strategy's proposal, changed in place)
 * and adds the layer's flags to cmd->fault_flags. */
void vcu_safety_tx(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, vcu_outputs_t *cmd);

/* The final check as a predicate: 1 if the command satisfies every rule (R1/R5 no
 * drive, R3, R4, R6 with the torque curve, R7, R8) for these inputs and the layer's
 * state before vcu_safety_tx updates it; vcu_safety_tx sends the safe command when it
 * does not. Pure: it changes nothing. */
uint8_t vcu_safety_rules_hold(const vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in,
                              const vcu_outputs_t *cmd);

/* Regenerative torque at the shaft (>= 0) that the machines report delivering in their
 * last status frames (a lost one delivers nothing): the drive motor's, and with the
 * clutch closed the ISG's and the engine's. R2 credits no more than this, and the
 * strategy's brake blending uses the same. */
int32_t vcu_regen_delivered_dNm(const vcu_inputs_t *in, uint8_t clutch_closed);

#endif /* VCU_SAFETY_H */
