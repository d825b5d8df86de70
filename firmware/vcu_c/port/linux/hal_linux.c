/* The HAL (port/vcu_hal.h) on Linux: SocketCAN and CLOCK_MONOTONIC.
 *
 * The tick has two sources: realtime, absolute 10 ms deadlines of CLOCK_MONOTONIC
 * (clock_nanosleep TIMER_ABSTIME); lockstep, the rig's RIG_Sync frame. In lockstep
 * hal_tick_wait() reads the socket until the sync, keeping the frames before it in a
 * small queue that hal_can_recv() then hands out, so the port's loop is the same.
 *
 * Error paths: a failed read or write is counted (rx_errors, tx_errors) and the loop
 * goes on: the interface going down (ENETDOWN) is a state a bus recovers from, and the
 * core's RX timeouts meanwhile bring the commands to the safe state. Nothing here
 * retries in a loop, so an error cannot make the program spin. Only an interface that
 * was removed ends the run (hal_linux_fatal()): the kernel unbinds the socket then,
 * and it would receive nothing again even if an interface of that name came back.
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
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#define PERIOD_NS 10000000L
#define LATE_BINS 10001 /* 1 us bins up to 10 ms; the last bin collects the rest */

static int can_fd = -1;
static hal_clock_t tick_clock;
static struct timespec next_deadline;
static int tick_started; /* 0 until the first hal_tick_wait */
static vcu_frame_t queue[HAL_LINUX_RX_QUEUE];
static uint32_t q_head;
static uint32_t q_len;
static volatile const sig_atomic_t *stop_flag;
static unsigned long late_hist[LATE_BINS];
static hal_linux_stats_t stats;
static unsigned long queue_drops; /* lockstep: frames beyond the queue */
static uint32_t sock_drops;       /* the kernel's drop counter of this socket (SO_RXQ_OVFL) */
static int fatal_errno;
static const char *iface_name = "";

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

static int stopped(void)
{
    return (stop_flag != NULL) && (*stop_flag != 0);
}

/* Count an error; say it once per kind (a link that is down fails every frame). */
static void count_error(unsigned long *counter, const char *what, int err)
{
    if (*counter == 0u) {
        fprintf(stderr, "vcu: %s on %s: %s (counted in the stop report; running on)\n", what, iface_name,
                strerror(err));
    }
    (*counter)++;
}

/* The interface is gone: the socket lost its binding for good. */
static int gone(int err)
{
    if ((err == ENODEV) || (err == ENXIO)) {
        if (fatal_errno == 0) {
            fprintf(stderr, "vcu: interface %s was removed (%s)\n", iface_name, strerror(err));
        }
        fatal_errno = err;
        return 1;
    }
    return 0;
}

/* After a failed wait: sleep one period relative to now, so that no error can turn
 * the loop into a busy one. */
static void pause_period(void)
{
    const struct timespec p = {.tv_sec = 0, .tv_nsec = PERIOD_NS};
    (void)nanosleep(&p, NULL);
}

/* bind() accepts an interface that is down and then reads nothing: ask its flags. Any
 * socket answers SIOCGIFFLAGS; AF_UNIX exists even where PF_CAN does not, so a down
 * interface is reported as such (exit 3) before a missing CAN protocol (exit 4). */
static int32_t check_up(const char *iface)
{
    struct ifreq ifr;
    const size_t len = strlen(iface);
    memset(&ifr, 0, sizeof ifr);
    if (len >= sizeof ifr.ifr_name) {
        fprintf(stderr, "vcu: interface name '%s' too long\n", iface);
        return HAL_ERR_IFACE;
    }
    memcpy(ifr.ifr_name, iface, len + 1u);
    const int fd = socket(AF_UNIX, SOCK_DGRAM, 0);
    if (fd < 0) {
        fprintf(stderr, "vcu: socket(AF_UNIX) for the interface flags: %s\n", strerror(errno));
        return HAL_ERR_SOCKET;
    }
    const int rc = ioctl(fd, SIOCGIFFLAGS, &ifr);
    const int err = errno;
    (void)close(fd);
    if (rc != 0) {
        fprintf(stderr, "vcu: flags of '%s' (SIOCGIFFLAGS): %s\n", iface, strerror(err));
        return HAL_ERR_IFACE;
    }
    if ((ifr.ifr_flags & IFF_UP) == 0) {
        fprintf(stderr, "vcu: interface '%s' is down (bring it up: ip link set up %s)\n", iface, iface);
        return HAL_ERR_IFACE;
    }
    return 0;
}

int32_t hal_linux_open(const char *iface, hal_clock_t clock, volatile const sig_atomic_t *stop)
{
    tick_clock = clock;
    stop_flag = stop;
    iface_name = iface;
    const unsigned int ifindex = if_nametoindex(iface);
    if (ifindex == 0u) {
        fprintf(stderr,
                "vcu: no CAN interface '%s' (create it: ip link add %s type vcan; ip link set up %s)\n",
                iface, iface, iface);
        return HAL_ERR_IFACE;
    }
    const int32_t up = check_up(iface);
    if (up != 0) {
        return up;
    }
    can_fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (can_fd < 0) {
        fprintf(stderr, "vcu: socket(PF_CAN): %s (is the can module loaded?)\n", strerror(errno));
        return HAL_ERR_SOCKET;
    }
    /* The kernel counts the frames it drops for a full receive queue; with this option
     * each received frame carries that count (ancillary data, see read_one). */
    const int one = 1;
    if (setsockopt(can_fd, SOL_SOCKET, SO_RXQ_OVFL, &one, (socklen_t)sizeof one) != 0) {
        fprintf(stderr, "vcu: SO_RXQ_OVFL: %s\n", strerror(errno));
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
    tick_started = 0; /* the tick grid starts at the first hal_tick_wait */
    return 0;
}

/* The kernel's filters pass only the controller's receive IDs (and RIG_Sync in
 * lockstep): frames of other IDs never reach the core, so its unknown-ID counter
 * counts only what passes the filters (none here; docs/hil.md). This is the hardware
 * acceptance filter of an MCU port, done by the kernel. */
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
        const int err = errno;
        if (gone(err) != 0) {
            return HAL_ERR_IFACE;
        }
        count_error(&stats.tx_errors, "send", err);
        return HAL_ERR_SOCKET;
    }
    stats.tx_frames++;
    return 0;
}

/* The drop counter travels with each frame once there were drops: the latest value is
 * the total so far (it cannot show drops after the last frame read). */
static void note_drops(struct msghdr *msg)
{
    for (struct cmsghdr *c = CMSG_FIRSTHDR(msg); c != NULL; c = CMSG_NXTHDR(msg, c)) {
        if ((c->cmsg_level == SOL_SOCKET) && (c->cmsg_type == SO_RXQ_OVFL) &&
            (c->cmsg_len >= CMSG_LEN(sizeof(uint32_t)))) {
            memcpy(&sock_drops, CMSG_DATA(c), sizeof sock_drops);
        }
    }
}

/* One frame from the socket: 0 none pending, 1 data frame, 2 sync frame, < 0 an
 * error (counted) or a frame the filters should have kept out. */
static int read_one(vcu_frame_t *out)
{
    struct can_frame cf;
    union {
        struct cmsghdr align;
        uint8_t buf[CMSG_SPACE(sizeof(uint32_t))];
    } ctrl;
    struct iovec iov = {.iov_base = &cf, .iov_len = sizeof cf};
    struct msghdr msg;
    memset(&msg, 0, sizeof msg);
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = ctrl.buf;
    msg.msg_controllen = sizeof ctrl.buf;
    const ssize_t n = recvmsg(can_fd, &msg, 0);
    if (n < 0) {
        const int err = errno;
        if ((err == EAGAIN) || (err == EWOULDBLOCK) || (err == EINTR)) {
            return 0;
        }
        if (gone(err) == 0) {
            count_error(&stats.rx_errors, "receive", err);
        }
        return -1;
    }
    stats.rx_frames++;
    note_drops(&msg);
    /* The filters pass only 11-bit data frames of the right IDs; anything else is an
     * anomaly, counted, and ends this tick's reading (bounded like any error). */
    if ((n != (ssize_t)sizeof cf) || ((cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0u)) {
        count_error(&stats.rx_errors, "receive (unexpected frame)", EPROTO);
        return -1;
    }
    out->id = (uint16_t)cf.can_id;
    out->dlc = (cf.can_dlc <= 8u) ? cf.can_dlc : 8u;
    memcpy(out->data, cf.data, out->dlc);
    return (cf.can_id == PHSB_RIG_SYNC_ID) ? 2 : 1;
}

int32_t hal_can_recv(vcu_frame_t *frame)
{
    if (q_len > 0u) {
        *frame = queue[q_head];
        q_head = (q_head + 1u) % HAL_LINUX_RX_QUEUE;
        q_len--;
        return 1;
    }
    if (tick_clock == HAL_CLOCK_LOCKSTEP) {
        return 0; /* in lockstep only what came before the sync belongs to this step */
    }
    const int kind = read_one(frame);
    if (kind < 0) {
        return (fatal_errno != 0) ? HAL_ERR_IFACE : HAL_ERR_SOCKET;
    }
    return (kind == 1) ? 1 : 0;
}

int32_t hal_linux_rx_pending(void)
{
    if (q_len > 0u) {
        return 1;
    }
    if (tick_clock == HAL_CLOCK_LOCKSTEP) {
        return 0;
    }
    struct pollfd p = {.fd = can_fd, .events = POLLIN};
    return ((poll(&p, 1, 0) == 1) && ((p.revents & POLLIN) != 0)) ? 1 : 0;
}

/* Lockstep tick: read until the rig's sync, queueing what comes before it. The queue
 * bounds the frames a step takes (HAL_LINUX_RX_QUEUE); the stop flag is looked at
 * between frames, so a flood without a sync cannot keep SIGTERM waiting. */
static uint32_t wait_sync(void)
{
    while ((stopped() == 0) && (fatal_errno == 0)) {
        struct pollfd p = {.fd = can_fd, .events = POLLIN};
        const int pr = poll(&p, 1, 200);
        if (pr < 0) {
            if (errno != EINTR) {
                count_error(&stats.tick_errors, "poll", errno);
                pause_period();
            }
            continue;
        }
        if (pr == 0) {
            continue;
        }
        vcu_frame_t f;
        int kind;
        while ((stopped() == 0) && ((kind = read_one(&f)) > 0)) {
            if (kind == 2) {
                return 0u;
            }
            if (q_len < HAL_LINUX_RX_QUEUE) {
                queue[(q_head + q_len) % HAL_LINUX_RX_QUEUE] = f;
                q_len++;
            } else {
                queue_drops++;
            }
        }
        /* An error was counted (the kernel hands a socket error out once): poll again,
         * which blocks until there is something to read. */
    }
    return 0u;
}

uint32_t hal_tick_wait(void)
{
    if (tick_clock == HAL_CLOCK_LOCKSTEP) {
        return wait_sync();
    }
    if (tick_started == 0) {
        /* The grid starts at the first wait, not at the socket's bind: the start-up in
         * between (a slow emulated machine: 300 ms seen) is no missed period. */
        (void)clock_gettime(CLOCK_MONOTONIC, &next_deadline);
        tick_started = 1;
    }
    ts_add_ns(&next_deadline, PERIOD_NS);
    int rc;
    while ((rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next_deadline, NULL)) == EINTR) {
        if (stopped() != 0) {
            return 0u;
        }
    }
    if (rc != 0) {
        count_error(&stats.tick_errors, "clock_nanosleep", rc);
        pause_period();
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

int hal_linux_fatal(void)
{
    return fatal_errno;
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
    out->rx_overflow = (unsigned long)sock_drops + queue_drops;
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
