/* The hardware abstraction a port implements around the portable core
 * (docs/porting.md). The core itself calls none of these: the port's loop does.
 *
 *   for (;;) {
 *       missed = hal_tick_wait();                      10 ms, absolute deadlines
 *       if (missed > 0) vcu_tick_missed(&v, missed);   timeouts count in time
 *       for (n = 0; n < BUDGET && hal_can_recv(&f) > 0; n++)
 *           vcu_rx_frame(&v, f.id, f.data, f.dlc);
 *       vcu_task_10ms(&v);
 *       while (vcu_tx_pop(&v, &f) == 1) (void)hal_can_send(&f);
 *   }
 *
 * BUDGET bounds the frames one tick takes, so that a flood cannot starve the task; the
 * rest wait for the next tick. Choose it above what the bus can carry in 10 ms of the
 * controller's own receive frames (the Linux port: 64 at 500 kbit/s, vcu_main.c).
 * Errors of hal_can_recv / hal_can_send are the port's to count; they must not make
 * the loop retry without waiting for the next tick.
 */
#ifndef VCU_HAL_H
#define VCU_HAL_H

#include <stdint.h>

#include "vcu_core.h"

/* Open the bus (500 kbit/s, 11-bit) accepting only these identifiers; 0 on success. */
int32_t hal_can_init(const uint16_t *rx_ids, uint32_t n_ids);
/* Queue a frame for transmission; 0 on success, < 0 when it could not be queued. */
int32_t hal_can_send(const vcu_frame_t *frame);
/* Take one received frame: 1 when one was pending, 0 when none, < 0 on a bus error
 * (the loop then stops taking frames until the next tick). */
int32_t hal_can_recv(vcu_frame_t *frame);
/* Block until the next 10 ms tick; returns the ticks missed since the last call
 * (0 normally; > 0 is an overrun the port counts, reports and hands to the core with
 * vcu_tick_missed). */
uint32_t hal_tick_wait(void);
/* Monotonic time in microseconds (diagnostics, jitter statistics). */
uint64_t hal_time_us(void);
/* The calibration to run with (from flash, a file, ...); NULL for the defaults. */
const vcu_calib_t *hal_calib_load(void);

#endif /* VCU_HAL_H */
