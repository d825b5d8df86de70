/* Linux specifics of the HAL implementation (hal_linux.c): opening the interface,
 * the tick source, and the statistics vcu_main reports. */
#ifndef HAL_LINUX_H
#define HAL_LINUX_H

#include <signal.h>
#include <stdint.h>

#include "vcu_hal.h"

typedef enum { HAL_CLOCK_REALTIME, HAL_CLOCK_LOCKSTEP } hal_clock_t;

#define HAL_ERR_IFACE  (-3) /* interface missing, down, not CAN, or removed while running */
#define HAL_ERR_SOCKET (-4) /* any other socket error (counted; the loop goes on) */

/* Lockstep: frames kept between two RIG_Sync frames; more are dropped and counted in
 * rx_overflow. The port's per-tick receive budget must not be smaller (vcu_main.c). */
#define HAL_LINUX_RX_QUEUE 64u

typedef struct {
    unsigned long ticks;       /* realtime ticks measured */
    unsigned long rx_frames;   /* frames read from the socket */
    unsigned long tx_frames;   /* frames the socket took */
    unsigned long overruns;    /* whole periods missed */
    unsigned long tx_errors;   /* frames the socket did not take (ENOBUFS, ENETDOWN, ...) */
    unsigned long rx_errors;   /* socket read errors other than "nothing pending" */
    unsigned long tick_errors; /* clock_nanosleep or poll failures (not EINTR) */
    /* Frames lost before the core: dropped by the kernel because the socket's receive
     * queue was full (SO_RXQ_OVFL), plus in lockstep those beyond HAL_LINUX_RX_QUEUE. */
    unsigned long rx_overflow;
    long late_p50_us; /* wake-up lateness against the deadline */
    long late_p99_us;
    long late_max_us;
} hal_linux_stats_t;

/* Open iface (0, HAL_ERR_IFACE or HAL_ERR_SOCKET, with a message printed). `stop`
 * ends a blocking tick wait when it becomes non-zero (the signal flag). */
int32_t hal_linux_open(const char *iface, hal_clock_t clock, volatile const sig_atomic_t *stop);
/* 1 when a received frame is waiting (after the loop's receive budget ran out). */
int32_t hal_linux_rx_pending(void);
/* 0 while the bus can be used; else the errno that ended it (the interface was
 * removed: the socket lost its binding and will receive nothing again). */
int hal_linux_fatal(void);
void hal_linux_stats(hal_linux_stats_t *out);
void hal_linux_close(void);

#endif /* HAL_LINUX_H */
