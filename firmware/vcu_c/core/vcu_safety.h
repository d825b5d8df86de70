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

/* The rules as ACSL predicates (Frama-C WP proves vcu_safety_tx/_rx against them:
 * `make prove`, docs/safety.md "Proven"). */
/* vcu_has: a source valid (1) or not (0), a logic function of its own so that the code's
 * test (vcu_safety.c's has()) and the rules meet on the same term.
 * vcu_no_drive (R1, R5): no positive torque towards the wheels (with the clutch closed the
 * engine and the ISG drive them too).
 * vcu_regen_forward (R3): regenerative drive-motor torque only while the shaft turns forward.
 * vcu_engine_side (R4): clutch and engine only where the engine can run, on a healthy engine
 * side; with the clutch open the engine gives no more than the ISG absorbs.
 * vcu_within_limits (R6): each machine within the limits it reports (0 while its limits
 * frame is lost). vcu_wheel_dNm (R8): the torque towards the wheels. */
/*@ logic integer vcu_has{L}(vcu_inputs_t *i, integer src) = ((i->valid & src) != 0) ? 1 : 0;

    predicate vcu_src{L}(vcu_inputs_t *i, integer src) = vcu_has(i, src) != 0;

    logic integer vcu_lim{L}(vcu_inputs_t *i, integer src, integer v) = (vcu_has(i, src) != 0) ? v : 0;

    predicate vcu_no_drive{L}(vcu_outputs_t *c) =
      c->tm_trq_dNm <= 0 && (c->clutch_closed != 0 ==> (c->eng_trq_dNm == 0 && c->isg_trq_dNm <= 0));

    predicate vcu_regen_forward{L}(vcu_calib_t *cal, vcu_inputs_t *i, vcu_outputs_t *c) =
      c->tm_trq_dNm < 0 ==> i->tm_spd_rpm > cal->regen_spd_min_rpm;

    predicate vcu_engine_side{L}(vcu_calib_t *cal, vcu_inputs_t *i, vcu_outputs_t *c,
                                 integer clutch_prev, integer eng_spd_fault) =
      (!(vcu_src(i, VCU_SRC_ENG) && vcu_src(i, VCU_SRC_ISG) && eng_spd_fault == 0) ==>
         (c->eng_trq_dNm == 0 && c->isg_trq_dNm == 0 && c->clutch_closed == 0)) &&
      (c->clutch_closed != 0 ==>
         ((clutch_prev != 0 ? cal->clutch_hold_min_rpm : cal->eng_spd_min_rpm) <= i->tm_spd_rpm &&
          i->tm_spd_rpm <= cal->eng_spd_max_rpm)) &&
      (c->clutch_closed == 0 ==>
         (0 <= c->eng_trq_dNm && c->eng_trq_dNm <= (c->isg_trq_dNm < 0 ? -c->isg_trq_dNm : 0))) &&
      (c->eng_trq_dNm > 0 ==>
         (c->eng_on != 0 && cal->eng_spd_min_rpm <= i->eng_spd_rpm &&
          i->eng_spd_rpm <= cal->eng_spd_max_rpm + cal->eng_spd_plaus_rpm &&
          (c->clutch_closed != 0 ==> i->tm_spd_rpm >= cal->eng_spd_min_rpm)));

    predicate vcu_within_limits{L}(vcu_inputs_t *i, vcu_outputs_t *c) =
      -vcu_lim(i, VCU_SRC_TM_LIM, i->tm_trq_gen_max_dNm) <= c->tm_trq_dNm <=
        vcu_lim(i, VCU_SRC_TM_LIM, i->tm_trq_mot_max_dNm) &&
      -vcu_lim(i, VCU_SRC_ISG_LIM, i->isg_trq_gen_max_dNm) <= c->isg_trq_dNm <=
        vcu_lim(i, VCU_SRC_ISG_LIM, i->isg_trq_mot_max_dNm) &&
      0 <= c->eng_trq_dNm;

    logic integer vcu_wheel_dNm{L}(vcu_outputs_t *c) =
      c->tm_trq_dNm + (c->clutch_closed != 0 ? c->eng_trq_dNm + c->isg_trq_dNm : 0);
*/

/*@ requires \valid(s);
    assigns *s;
    ensures s->release_wait == 1 && s->drive_prev_dNm == 0 && s->clutch_prev == 0;
    ensures s->acc_fault == 0 && s->trq_fault == 0 && s->eng_spd_fault == 0 && s->brake_override == 0; */
void vcu_safety_init(vcu_safety_t *s);
/* For bindings that test the hooks on their own: the state's size. */
uint32_t vcu_sizeof_safety(void);

/* Input hook: updates the layer's state from this step's inputs, adds its flags to
 * *faults, and returns the accelerator (pml) the strategy may act on. */
/* R5: a torque-cutting condition seen in the inputs holds the release latch (cut_latches), and
 * only a released accelerator, seen in a valid pedal frame, lets it go (release_by_driver).
 * R1's inputs: the brake as the pedal frame gives it (at most 1000), held while the frame is
 * lost (brake_held); both pedals pressed set the override, which only a release clears. The
 * strategy sees an accelerator only while drive is allowed (drive_gate). */
/*@ requires \valid(s) && \valid_read(cal) && \valid_read(in) && \valid(faults);
    requires \separated(s, cal, in, faults);
    assigns s->acc_fault, s->brake_override, s->brk_held_pml, s->release_wait, *faults;
    ensures cut_latches:
      ((in->valid & (VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM | VCU_SRC_PEDAL)) !=
         (VCU_SRC_TM | VCU_SRC_TM_LIM | VCU_SRC_BMS | VCU_SRC_BMS_LIM | VCU_SRC_PEDAL) ||
       s->acc_fault != 0 || s->trq_fault != 0) ==> s->release_wait != 0;
    ensures release_by_driver:
      (\old(s->release_wait) != 0 && s->release_wait == 0) ==>
        (vcu_src(in, VCU_SRC_PEDAL) && in->acc_pedal_pml <= cal->pedal_deadband_pml);
    ensures acc_range: (vcu_src(in, VCU_SRC_PEDAL) && in->acc_pedal_pml > 1000) ==> s->acc_fault != 0;
    ensures brake_held:
      vcu_src(in, VCU_SRC_PEDAL) ?
        s->brk_held_pml == (in->brk_pedal_pml < 1000 ? in->brk_pedal_pml : 1000) :
        s->brk_held_pml == \old(s->brk_held_pml);
    ensures both_pedals:
      (vcu_src(in, VCU_SRC_PEDAL) && in->acc_pedal_pml > cal->pedal_both_pml &&
       (in->brk_pedal_pml < 1000 ? in->brk_pedal_pml : 1000) > cal->pedal_both_pml) ==>
        s->brake_override != 0;
    ensures override_release:
      (\old(s->brake_override) != 0 && s->brake_override == 0) ==>
        (vcu_src(in, VCU_SRC_PEDAL) && in->acc_pedal_pml <= cal->pedal_deadband_pml);
    ensures acc_fault_release:
      (\old(s->acc_fault) != 0 && s->acc_fault == 0) ==>
        (vcu_src(in, VCU_SRC_PEDAL) && in->acc_pedal_pml <= cal->pedal_deadband_pml);
    ensures drive_gate:
      \result != 0 ==>
        (vcu_src(in, VCU_SRC_PEDAL) && s->release_wait == 0 && s->acc_fault == 0 && s->brake_override == 0 &&
         \result == in->acc_pedal_pml && \result <= 1000); */
uint16_t vcu_safety_rx(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, uint32_t *faults);

/* Output hook: enforces the rules on cmd (the strategy's proposal, changed in place)
 * and adds the layer's flags to cmd->fault_flags. */
/* R1 (brake_priority): brake pressed (the held reading while the pedal frame is lost), or
 * both pedals. R5 (no_drive_unless_allowed): no drive without a valid pedal, while the
 * release latch is set, on an accelerator fault. R5 (torque_cut_stops): a torque-cutting
 * fault (the strategy's safe stop, the drive motor or the BMS lost, torque monitoring) stops
 * the drive and sets the latch that only the accelerator's release clears (vcu_safety_rx);
 * this hook never clears it. pedal_state_kept: rx alone updates the driver's state. */
/*@ requires \valid(s) && \valid_read(cal) && \valid_read(in) && \valid(cmd);
    requires \separated(s, cal, in, cmd);
    assigns *s, *cmd;
    ensures brake_priority:
      (s->brk_held_pml > cal->pedal_deadband_pml || s->brake_override != 0) ==> vcu_no_drive(cmd);
    ensures no_drive_unless_allowed:
      (!vcu_src(in, VCU_SRC_PEDAL) || s->release_wait != 0 || s->acc_fault != 0) ==> vcu_no_drive(cmd);
    ensures torque_cut_stops:
      ((\old(cmd->fault_flags) & VCU_F_SAFE_STOP) != 0 || !vcu_src(in, VCU_SRC_TM) ||
       !vcu_src(in, VCU_SRC_BMS) || s->trq_fault != 0) ==>
        (s->release_wait != 0 && (cmd->fault_flags & VCU_F_SAFE_STOP) != 0 && vcu_no_drive(cmd) &&
         cmd->clutch_closed == 0 && cmd->eng_on == 0 && cmd->eng_trq_dNm == 0);
    ensures latch_kept: \old(s->release_wait) != 0 ==> s->release_wait != 0;
    ensures direction: vcu_regen_forward(cal, in, cmd);
    ensures engine_speed: vcu_engine_side(cal, in, cmd, \old(s->clutch_prev), s->eng_spd_fault);
    ensures engine_side_off:
      !(vcu_src(in, VCU_SRC_ENG) && vcu_src(in, VCU_SRC_ISG) && s->eng_spd_fault == 0) ==> cmd->eng_on == 0;
    ensures limits:
      -vcu_lim(in, VCU_SRC_TM_LIM, in->tm_trq_gen_max_dNm) <= cmd->tm_trq_dNm <=
        vcu_lim(in, VCU_SRC_TM_LIM, in->tm_trq_mot_max_dNm) &&
      -vcu_lim(in, VCU_SRC_ISG_LIM, in->isg_trq_gen_max_dNm) <= cmd->isg_trq_dNm <=
        vcu_lim(in, VCU_SRC_ISG_LIM, in->isg_trq_mot_max_dNm) &&
      0 <= cmd->eng_trq_dNm;
    ensures rate:
      vcu_wheel_dNm(cmd) <= (\old(s->drive_prev_dNm) + cal->drive_rate_max_dNm_per_step > 0 ?
                              \old(s->drive_prev_dNm) + cal->drive_rate_max_dNm_per_step : 0);
    ensures pedal_state_kept:
      s->brk_held_pml == \old(s->brk_held_pml) && s->brake_override == \old(s->brake_override) &&
      s->acc_fault == \old(s->acc_fault);
    ensures next_step:
      s->clutch_prev == cmd->clutch_closed &&
      s->drive_prev_dNm == (vcu_wheel_dNm(cmd) > 0 ? vcu_wheel_dNm(cmd) : 0); */
void vcu_safety_tx(vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in, vcu_outputs_t *cmd);

/* The final check as a predicate: 1 if the command satisfies every rule (R1/R5 no
 * drive, R3, R4, R6 with the torque curve, R7, R8) for these inputs and the layer's
 * state before vcu_safety_tx updates it; vcu_safety_tx sends the safe command when it
 * does not. Pure: it changes nothing. */
/*@ requires \valid_read(s) && \valid_read(cal) && \valid_read(in) && \valid_read(cmd);
    assigns \nothing;
    ensures \result != 0 ==>
      (((vcu_src(in, VCU_SRC_PEDAL) && s->release_wait == 0 && s->acc_fault == 0 && s->brake_override == 0 &&
         s->brk_held_pml <= cal->pedal_deadband_pml) || vcu_no_drive(cmd)) &&
       vcu_regen_forward(cal, in, cmd) && vcu_engine_side(cal, in, cmd, s->clutch_prev, s->eng_spd_fault) &&
       vcu_within_limits(in, cmd) &&
       vcu_wheel_dNm(cmd) <= s->drive_prev_dNm + cal->drive_rate_max_dNm_per_step); */
uint8_t vcu_safety_rules_hold(const vcu_safety_t *s, const vcu_calib_t *cal, const vcu_inputs_t *in,
                              const vcu_outputs_t *cmd);

/* Regenerative torque at the shaft (>= 0) that the machines report delivering in their
 * last status frames (a lost one delivers nothing): the drive motor's, and with the
 * clutch closed the ISG's and the engine's. R2 credits no more than this, and the
 * strategy's brake blending uses the same. */
/*@ requires \valid_read(in);
    assigns \nothing;
    ensures \result >= 0; */
int32_t vcu_regen_delivered_dNm(const vcu_inputs_t *in, uint8_t clutch_closed);

#endif /* VCU_SAFETY_H */
