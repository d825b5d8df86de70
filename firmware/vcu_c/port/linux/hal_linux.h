/* Linux specifics of the HAL implementation (hal_linux.c): opening the interface,
 * the tick source, and the statistics vcu_main reports. */
#ifndef HAL_LINUX_H
#define HAL_LINUX_H

#include <signal.h>
#include <stdint.h>

#include "vcu_hal.h"

typedef enum { HAL_CLOCK_REALTIME, HAL_CLOCK_LOCKSTEP } hal_clock_t;

#define HAL_ERR_IFACE  (-3)
#define HAL_ERR_SOCKET (-4)

typedef struct {
    unsigned long ticks;     /* realtime ticks measured */
    unsigned long overruns;  /* whole periods missed */
    unsigned long tx_errors; /* frames the socket did not take */
    unsigned long rx_overflow;
    long late_p50_us; /* wake-up lateness against the deadline */
    long late_p99_us;
    long late_max_us;
} hal_linux_stats_t;

/* Open iface (0, HAL_ERR_IFACE or HAL_ERR_SOCKET, with a message printed). `stop`
 * ends a blocking tick wait when it becomes non-zero (the signal flag). */
int32_t hal_linux_open(const char *iface, hal_clock_t clock, volatile const sig_atomic_t *stop);
void hal_linux_stats(hal_linux_stats_t *out);
void hal_linux_close(void);

#endif /* HAL_LINUX_H */
