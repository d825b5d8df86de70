/* The HAL (port/vcu_hal.h) on Linux: SocketCAN and CLOCK_MONOTONIC.
 *
 * The tick has two sources: realtime, absolute 10 ms deadlines of CLOCK_MONOTONIC
 * (clock_nanosleep TIMER_ABSTIME); lockstep, the rig's RIG_Sync frame. In lockstep
 * hal_tick_wait() reads the socket until the sync, keeping the frames before it in a
 * small queue that hal_can_recv() then hands out, so the port's loop is the same.
 */
#define _GNU_SOURCE
#include "hal_linux.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define PERIOD_NS 10000000L
#define QUEUE_LEN 64u
#define LATE_BINS 10001 /* 1 us bins up to 10 ms; the last bin collects the rest */

static int can_fd = -1;
static hal_clock_t tick_clock;
static struct timespec next_deadline;
static vcu_frame_t queue[QUEUE_LEN];
static uint32_t q_head;
static uint32_t q_len;
static volatile const sig_atomic_t *stop_flag;
static unsigned long late_hist[LATE_BINS];
static hal_linux_stats_t stats;

static void ts_add_ns(struct timespec *t, long ns)
{
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) {
        t->tv_nsec -= 1000000000L;
        t->tv_sec++;
    }
}

static long ts_diff_ns(const struct timespec *a, const struct timespec *b)
{
    return (long)(a->tv_sec - b->tv_sec) * 1000000000L + (a->tv_nsec - b->tv_nsec);
}

int32_t hal_linux_open(const char *iface, hal_clock_t clock, volatile const sig_atomic_t *stop)
{
    tick_clock = clock;
    stop_flag = stop;
    const unsigned int ifindex = if_nametoindex(iface);
    if (ifindex == 0u) {
        fprintf(stderr,
                "vcu: no CAN interface '%s' (create it: ip link add %s type vcan; ip link set up %s)\n",
                iface, iface, iface);
        return HAL_ERR_IFACE;
    }
    can_fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (can_fd < 0) {
        fprintf(stderr, "vcu: socket(PF_CAN): %s (is the can module loaded?)\n", strerror(errno));
        return HAL_ERR_SOCKET;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)ifindex;
    if (bind(can_fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        fprintf(stderr, "vcu: bind to %s: %s\n", iface, strerror(errno));
        return HAL_ERR_IFACE;
    }
    (void)clock_gettime(CLOCK_MONOTONIC, &next_deadline);
    return 0;
}

int32_t hal_can_init(const uint16_t *rx_ids, uint32_t n_ids)
{
    struct can_filter filters[32];
    uint32_t n = 0u;
    for (uint32_t i = 0u; (i < n_ids) && (n < 31u); i++) {
        filters[n].can_id = rx_ids[i];
        filters[n].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
        n++;
    }
    if (tick_clock == HAL_CLOCK_LOCKSTEP) {
        filters[n].can_id = PHSB_RIG_SYNC_ID;
        filters[n].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
        n++;
    }
    if (setsockopt(can_fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, (socklen_t)(n * sizeof filters[0])) != 0) {
        fprintf(stderr, "vcu: CAN_RAW_FILTER: %s\n", strerror(errno));
        return HAL_ERR_SOCKET;
    }
    return 0;
}

int32_t hal_can_send(const vcu_frame_t *frame)
{
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = frame->id;
    cf.can_dlc = frame->dlc;
    memcpy(cf.data, frame->data, frame->dlc);
    if (write(can_fd, &cf, sizeof cf) != (ssize_t)sizeof cf) {
        stats.tx_errors++;
        return -1;
    }
    return 0;
}

/* One frame from the socket (0 none, 1 data frame, 2 sync frame); others dropped. */
static int read_one(vcu_frame_t *out)
{
    struct can_frame cf;
    for (;;) {
        if (read(can_fd, &cf, sizeof cf) != (ssize_t)sizeof cf) {
            return 0;
        }
        if ((cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0u) {
            continue;
        }
        out->id = (uint16_t)cf.can_id;
        out->dlc = (cf.can_dlc <= 8u) ? cf.can_dlc : 8u;
        memcpy(out->data, cf.data, out->dlc);
        return (cf.can_id == PHSB_RIG_SYNC_ID) ? 2 : 1;
    }
}

int32_t hal_can_recv(vcu_frame_t *frame)
{
    if (q_len > 0u) {
        *frame = queue[q_head];
        q_head = (q_head + 1u) % QUEUE_LEN;
        q_len--;
        return 1;
    }
    if (tick_clock == HAL_CLOCK_LOCKSTEP) {
        return 0; /* in lockstep only what came before the sync belongs to this step */
    }
    return (read_one(frame) == 1) ? 1 : 0;
}

static uint32_t wait_sync(void)
{
    while ((stop_flag == NULL) || (*stop_flag == 0)) {
        struct pollfd p = {.fd = can_fd, .events = POLLIN};
        if (poll(&p, 1, 200) <= 0) {
            continue;
        }
        vcu_frame_t f;
        int kind;
        while ((kind = read_one(&f)) != 0) {
            if (kind == 2) {
                return 0u;
            }
            if (q_len < QUEUE_LEN) {
                queue[(q_head + q_len) % QUEUE_LEN] = f;
                q_len++;
            } else {
                stats.rx_overflow++;
            }
        }
    }
    return 0u;
}

uint32_t hal_tick_wait(void)
{
    if (tick_clock == HAL_CLOCK_LOCKSTEP) {
        return wait_sync();
    }
    ts_add_ns(&next_deadline, PERIOD_NS);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next_deadline, NULL) == EINTR) {
        if ((stop_flag != NULL) && (*stop_flag != 0)) {
            return 0u;
        }
    }
    struct timespec now;
    (void)clock_gettime(CLOCK_MONOTONIC, &now);
    long late = ts_diff_ns(&now, &next_deadline);
    uint32_t missed = 0u;
    if (late >= PERIOD_NS) { /* whole periods missed: count them, keep the grid */
        missed = (uint32_t)(late / PERIOD_NS);
        ts_add_ns(&next_deadline, (long)missed * PERIOD_NS);
        late -= (long)missed * PERIOD_NS;
        stats.overruns += missed;
    }
    const long bin = (late < 0) ? 0 : (((late / 1000) < LATE_BINS) ? (late / 1000) : (LATE_BINS - 1));
    late_hist[bin]++;
    stats.ticks++;
    stats.late_max_us = ((late / 1000) > stats.late_max_us) ? (late / 1000) : stats.late_max_us;
    return missed;
}

uint64_t hal_time_us(void)
{
    struct timespec now;
    (void)clock_gettime(CLOCK_MONOTONIC, &now);
    return (uint64_t)now.tv_sec * 1000000u + (uint64_t)now.tv_nsec / 1000u;
}

const vcu_calib_t *hal_calib_load(void)
{
    return NULL; /* the compiled-in defaults */
}

static long percentile_us(double q)
{
    const unsigned long target = (unsigned long)(q * (double)stats.ticks);
    unsigned long acc = 0u;
    for (long i = 0; i < LATE_BINS; i++) {
        acc += late_hist[i];
        if (acc > target) {
            return i;
        }
    }
    return LATE_BINS - 1;
}

void hal_linux_stats(hal_linux_stats_t *out)
{
    *out = stats;
    out->late_p50_us = (stats.ticks > 0u) ? percentile_us(0.50) : 0;
    out->late_p99_us = (stats.ticks > 0u) ? percentile_us(0.99) : 0;
}

void hal_linux_close(void)
{
    if (can_fd >= 0) {
        (void)close(can_fd);
        can_fd = -1;
    }
}
