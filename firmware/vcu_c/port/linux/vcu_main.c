/* vcu: the controller as a Linux process on SocketCAN.
 *
 *   vcu --iface vcan0 --clock realtime|lockstep [--quiet]
 *
 * realtime: the 10 ms task runs on absolute deadlines of CLOCK_MONOTONIC
 *           (clock_nanosleep TIMER_ABSTIME); late wake-ups are measured and missed
 *           periods counted as overruns.
 * lockstep: the task runs once per RIG_Sync frame from the rig, after the frames the
 *           rig sent before it; a regression then runs as fast as the rig and is
 *           deterministic.
 * On SIGINT/SIGTERM it sends one all-zero command (no torque, engine off, clutch
 * open), prints why it stopped with its statistics, and exits 0.
 *
 * Exit codes: 0 stopped by a signal, 2 bad option, 3 interface missing or down,
 * 4 socket error.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <sys/mman.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "vcu_core.h"
#include "vcu_e2e.h"

#define EXIT_USAGE  2
#define EXIT_IFACE  3
#define EXIT_SOCKET 4
#define PERIOD_NS   10000000L
#define LATE_BINS   10001 /* 1 us bins up to 10 ms; the last bin collects the rest */

static volatile sig_atomic_t stop_signal;
static unsigned long late_hist[LATE_BINS];
static vcu_t vcu;

static void on_signal(int sig)
{
    stop_signal = sig;
}

static void usage(FILE *fp)
{
    fputs("usage: vcu --iface IFACE --clock realtime|lockstep [--quiet]\n"
          "  IFACE: a SocketCAN interface (vcan0, can0, ...)\n"
          "exit codes: 0 stopped by SIGINT/SIGTERM, 2 bad option, 3 interface missing or down,"
          " 4 socket error\n",
          fp);
}

static int open_can(const char *iface, int lockstep)
{
    const unsigned int ifindex = if_nametoindex(iface);
    if (ifindex == 0u) {
        fprintf(stderr,
                "vcu: no CAN interface '%s' (create it: ip link add %s type vcan; ip link set up %s)\n",
                iface, iface, iface);
        exit(EXIT_IFACE);
    }
    const int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (fd < 0) {
        fprintf(stderr, "vcu: socket(PF_CAN): %s (is the can module loaded?)\n", strerror(errno));
        exit(EXIT_SOCKET);
    }
    uint16_t ids[PHSB_MSG_COUNT + 1u];
    uint32_t n = vcu_rx_ids(ids, PHSB_MSG_COUNT);
    if (lockstep != 0) {
        ids[n++] = (uint16_t)PHSB_RIG_SYNC_ID;
    }
    struct can_filter filters[PHSB_MSG_COUNT + 1u];
    for (uint32_t i = 0u; i < n; i++) {
        filters[i].can_id = ids[i];
        filters[i].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    }
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, (socklen_t)(n * sizeof filters[0])) != 0) {
        fprintf(stderr, "vcu: CAN_RAW_FILTER: %s\n", strerror(errno));
        exit(EXIT_SOCKET);
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        fprintf(stderr, "vcu: bind to %s: %s\n", iface, strerror(errno));
        exit(EXIT_IFACE);
    }
    return fd;
}

static unsigned long tx_errors;

static void send_frame(int fd, const vcu_frame_t *f)
{
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = f->id;
    cf.can_dlc = f->dlc;
    memcpy(cf.data, f->data, f->dlc);
    if (write(fd, &cf, sizeof cf) != (ssize_t)sizeof cf) {
        tx_errors++;
    }
}

/* Hand every pending frame to the core; returns 1 if a RIG_Sync frame came (lockstep). */
static int drain(int fd, int stop_at_sync)
{
    struct can_frame cf;
    while (read(fd, &cf, sizeof cf) == (ssize_t)sizeof cf) {
        if ((cf.can_id & CAN_EFF_FLAG) != 0u) {
            continue;
        }
        if (cf.can_id == PHSB_RIG_SYNC_ID) {
            if (stop_at_sync != 0) {
                return 1;
            }
            continue;
        }
        vcu_rx_frame(&vcu, cf.can_id, cf.data, cf.can_dlc);
    }
    return 0;
}

static void run_task_and_send(int fd)
{
    vcu_task_10ms(&vcu);
    vcu_frame_t f;
    while (vcu_tx_pop(&vcu, &f) != 0u) {
        send_frame(fd, &f);
    }
}

/* The safe command: all torques zero, engine off, clutch open, no friction request
 * change (the chassis keeps its own brake). Sent once when stopping. */
static void send_safe_command(int fd)
{
    uint8_t buf[8];
    const phsb_vcu_ptcmd_t pt = {0};
    phsb_vcu_ptcmd_pack(buf, &pt);
    vcu_frame_t f = {.id = (uint16_t)PHSB_VCU_PTCMD_ID, .dlc = (uint8_t)PHSB_VCU_PTCMD_DLC};
    memcpy(f.data, buf, sizeof buf);
    vcu_e2e_seal(f.id, f.data, f.dlc, (uint8_t)(vcu.tx_counter[PHSB_MSG_VCU_PTCMD] & 0x0Fu));
    send_frame(fd, &f);
}

static long ts_diff_ns(const struct timespec *a, const struct timespec *b)
{
    return (long)(a->tv_sec - b->tv_sec) * 1000000000L + (a->tv_nsec - b->tv_nsec);
}

static void ts_add_ns(struct timespec *t, long ns)
{
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) {
        t->tv_nsec -= 1000000000L;
        t->tv_sec++;
    }
}

static long percentile_us(unsigned long total, double q)
{
    const unsigned long target = (unsigned long)(q * (double)total);
    unsigned long acc = 0u;
    for (long i = 0; i < LATE_BINS; i++) {
        acc += late_hist[i];
        if (acc > target) {
            return i;
        }
    }
    return LATE_BINS - 1;
}

int main(int argc, char **argv)
{
    const char *iface = NULL;
    const char *clock_name = NULL;
    int quiet = 0;
    for (int i = 1; i < argc; i++) {
        if ((strcmp(argv[i], "--iface") == 0) && (i + 1 < argc)) {
            iface = argv[++i];
        } else if ((strcmp(argv[i], "--clock") == 0) && (i + 1 < argc)) {
            clock_name = argv[++i];
        } else if (strcmp(argv[i], "--quiet") == 0) {
            quiet = 1;
        } else if ((strcmp(argv[i], "-h") == 0) || (strcmp(argv[i], "--help") == 0)) {
            usage(stdout);
            return 0;
        } else {
            fprintf(stderr, "vcu: unknown option '%s'\n", argv[i]);
            usage(stderr);
            return EXIT_USAGE;
        }
    }
    if ((iface == NULL) || (clock_name == NULL) ||
        ((strcmp(clock_name, "realtime") != 0) && (strcmp(clock_name, "lockstep") != 0))) {
        usage(stderr);
        return EXIT_USAGE;
    }
    const int lockstep = (strcmp(clock_name, "lockstep") == 0);
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    (void)sigaction(SIGINT, &sa, NULL);
    (void)sigaction(SIGTERM, &sa, NULL);

    const int fd = open_can(iface, lockstep);
    vcu_init(&vcu, NULL);
    int rt_prio = 0;
    if (lockstep == 0) {
        /* Real-time scheduling and locked memory where allowed (root or CAP_SYS_NICE);
         * without them the loop still runs, with the kernel's ordinary latency. */
        const struct sched_param sp = {.sched_priority = 80};
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) {
            rt_prio = sp.sched_priority;
        }
        (void)mlockall(MCL_CURRENT | MCL_FUTURE);
    }
    if (quiet == 0) {
        fprintf(stderr, "vcu: running on %s, %s clock%s\n", iface, clock_name,
                (rt_prio > 0) ? ", SCHED_FIFO 80" : ((lockstep == 0) ? ", ordinary scheduling" : ""));
    }
    unsigned long steps = 0u;
    unsigned long overruns = 0u;
    unsigned long late_n = 0u;
    long late_max_ns = 0;
    struct timespec next;
    (void)clock_gettime(CLOCK_MONOTONIC, &next);
    while (stop_signal == 0) {
        if (lockstep != 0) {
            struct pollfd p = {.fd = fd, .events = POLLIN};
            const int r = poll(&p, 1, 200);
            if ((r < 0) && (errno != EINTR)) {
                fprintf(stderr, "vcu: poll: %s\n", strerror(errno));
                return EXIT_SOCKET;
            }
            if ((r > 0) && (drain(fd, 1) != 0)) {
                run_task_and_send(fd);
                steps++;
            }
            continue;
        }
        ts_add_ns(&next, PERIOD_NS);
        const int rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        if (rc == EINTR) {
            continue;
        }
        struct timespec now;
        (void)clock_gettime(CLOCK_MONOTONIC, &now);
        long late = ts_diff_ns(&now, &next);
        if (late >= PERIOD_NS) { /* whole periods missed: count them, keep the grid */
            const long missed = late / PERIOD_NS;
            overruns += (unsigned long)missed;
            ts_add_ns(&next, missed * PERIOD_NS);
            late -= missed * PERIOD_NS;
        }
        const long bin = (late < 0) ? 0 : ((late / 1000) < LATE_BINS ? late / 1000 : LATE_BINS - 1);
        late_hist[bin]++;
        late_n++;
        late_max_ns = (late > late_max_ns) ? late : late_max_ns;
        (void)drain(fd, 0);
        run_task_and_send(fd);
        steps++;
    }
    send_safe_command(fd);
    vcu_rx_stats_t st;
    vcu_rx_stats(&vcu, &st);
    fprintf(stderr, "vcu: stopped by %s after %lu steps; zero-torque command sent\n",
            (stop_signal == SIGINT) ? "SIGINT" : "SIGTERM", steps);
    fprintf(stderr,
            "vcu: stats steps=%lu overruns=%lu tx_errors=%lu rx_unknown=%lu rx_bad_length=%lu "
            "rx_bad_e2e=%lu sched_fifo=%d",
            steps, overruns, tx_errors, (unsigned long)st.unknown_id, (unsigned long)st.bad_length,
            (unsigned long)st.bad_e2e, rt_prio);
    if (late_n > 0u) {
        fprintf(stderr, " period_err_p50_us=%ld period_err_p99_us=%ld period_err_max_us=%ld",
                percentile_us(late_n, 0.50), percentile_us(late_n, 0.99), late_max_ns / 1000);
    }
    fputc('\n', stderr);
    (void)close(fd);
    return 0;
}
