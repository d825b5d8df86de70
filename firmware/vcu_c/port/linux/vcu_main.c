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
 * 4 socket error, 5 calibration rejected.
 */
#define _GNU_SOURCE
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>

#include "hal_linux.h"
#include "vcu_core.h"
#include "vcu_e2e.h"

#define EXIT_USAGE  2
#define EXIT_IFACE  3
#define EXIT_SOCKET 4
#define EXIT_CALIB  5

static volatile sig_atomic_t stop_signal;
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
          " 4 socket error, 5 calibration rejected\n",
          fp);
}

/* The safe command: all torques zero, engine off, clutch open. Sent once when stopping. */
static void send_safe_command(void)
{
    const phsb_vcu_ptcmd_t pt = {0};
    vcu_frame_t f = {.id = (uint16_t)PHSB_VCU_PTCMD_ID, .dlc = (uint8_t)PHSB_VCU_PTCMD_DLC};
    phsb_vcu_ptcmd_pack(f.data, &pt);
    vcu_e2e_seal(f.id, f.data, f.dlc, (uint8_t)(vcu.tx_counter[PHSB_MSG_VCU_PTCMD] & 0x0Fu));
    (void)hal_can_send(&f);
}

/* The port's loop of port/vcu_hal.h. */
static unsigned long run(void)
{
    unsigned long steps = 0u;
    vcu_frame_t f;
    while (stop_signal == 0) {
        (void)hal_tick_wait();
        if (stop_signal != 0) {
            break;
        }
        while (hal_can_recv(&f) > 0) {
            (void)vcu_rx_frame(&vcu, f.id, f.data, f.dlc); /* rejections are counted */
        }
        (void)vcu_task_10ms(&vcu); /* initialised: cannot fail */
        while (vcu_tx_pop(&vcu, &f) == 1) {
            (void)hal_can_send(&f);
        }
        steps++;
    }
    return steps;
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

    const int32_t rc =
        hal_linux_open(iface, lockstep ? HAL_CLOCK_LOCKSTEP : HAL_CLOCK_REALTIME, &stop_signal);
    if (rc != 0) {
        return (rc == HAL_ERR_IFACE) ? EXIT_IFACE : EXIT_SOCKET;
    }
    uint16_t ids[PHSB_MSG_COUNT];
    if (hal_can_init(ids, vcu_rx_ids(ids, PHSB_MSG_COUNT)) != 0) {
        return EXIT_SOCKET;
    }
    const vcu_calib_t *cal = hal_calib_load();
    if (vcu_init(&vcu, cal) != VCU_OK) {
        fprintf(stderr, "vcu: calibration rejected (%s); not starting\n",
                vcu_calib_problem((cal != NULL) ? cal : &vcu_calib_default));
        return EXIT_CALIB;
    }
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
    const unsigned long steps = run();
    send_safe_command();
    vcu_rx_stats_t st;
    vcu_rx_stats(&vcu, &st);
    hal_linux_stats_t hs;
    hal_linux_stats(&hs);
    fprintf(stderr, "vcu: stopped by %s after %lu steps; zero-torque command sent\n",
            (stop_signal == SIGINT) ? "SIGINT" : "SIGTERM", steps);
    fprintf(
        stderr,
        "vcu: stats steps=%lu overruns=%lu tx_errors=%lu rx_overflow=%lu rx_unknown=%lu rx_bad_length=%lu "
        "rx_bad_e2e=%lu sched_fifo=%d",
        steps, hs.overruns, hs.tx_errors, hs.rx_overflow, (unsigned long)st.unknown_id,
        (unsigned long)st.bad_length, (unsigned long)st.bad_e2e, rt_prio);
    if (hs.ticks > 0u) {
        fprintf(stderr, " period_err_p50_us=%ld period_err_p99_us=%ld period_err_max_us=%ld", hs.late_p50_us,
                hs.late_p99_us, hs.late_max_us);
    }
    fputc('\n', stderr);
    hal_linux_close();
    return 0;
}
