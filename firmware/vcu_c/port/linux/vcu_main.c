/* vcu: the controller as a Linux process on SocketCAN.
 *
 *   vcu --iface vcan0 --clock realtime|lockstep [--quiet]
 *
 * realtime: the 10 ms task runs on absolute deadlines of CLOCK_MONOTONIC
 *           (clock_nanosleep TIMER_ABSTIME); late wake-ups are measured and missed
 *           periods counted as overruns and handed to the core (vcu_tick_missed), so
 *           its RX timeouts count in time, not in tasks run.
 * lockstep: the task runs once per RIG_Sync frame from the rig, after the frames the
 *           rig sent before it; a regression then runs as fast as the rig and is
 *           deterministic.
 * Each tick takes at most RX_BUDGET received frames; the rest wait for the next tick
 * (counted as rx_deferred), so a flood cannot starve the task.
 * On SIGINT/SIGTERM it sends a safe VCU_PtCmd (no torque, engine off, clutch open) and
 * a safe VCU_AuxCmd (work mode SAFE; see send_stop_commands for the brake), prints why
 * it stopped with its statistics, and exits 0.
 *
 * Exit codes: 0 stopped by a signal, 2 bad option, 3 interface missing or down,
 * 4 socket error (also: the interface was removed while running), 5 calibration
 * rejected.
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

/* Frames taken per 10 ms tick. A 500 kbit/s bus carries at most 63 frames of 4 data
 * bytes (CHS_Speed, the shortest the VCU receives; 79 bits without stuffing) in 10 ms,
 * and its normal traffic is 9 frames: on a real bus at that rate frames of the right
 * length are deferred only after an overrun on a saturated bus, and otherwise only a
 * flood (vcan has no bit rate) is. 64 reads and checks are a small part of the period,
 * so the task keeps it whatever arrives. */
#define RX_BUDGET 64u
#if RX_BUDGET < HAL_LINUX_RX_QUEUE
#error "the receive budget must take a whole lockstep queue in one step"
#endif

static volatile sig_atomic_t stop_signal;
static vcu_t vcu;

typedef struct {
    unsigned long steps;
    unsigned long rx_deferred; /* ticks that ended their reading at RX_BUDGET with frames left */
} loop_stats_t;

static void on_signal(int sig)
{
    stop_signal = sig;
}

static void usage(FILE *fp)
{
    fputs("usage: vcu --iface IFACE --clock realtime|lockstep [--quiet]\n"
          "  IFACE: a SocketCAN interface (vcan0, can0, ...), up\n"
          "exit codes: 0 stopped by SIGINT/SIGTERM, 2 bad option, 3 interface missing or down,"
          " 4 socket error (or the interface removed while running), 5 calibration rejected\n",
          fp);
}

/* Seal with the message's own alive counter, continuing the sequence the core sends. */
static void send_sealed(uint32_t msg, uint16_t id, uint8_t dlc, const uint8_t payload[8])
{
    vcu_frame_t f = {.id = id, .dlc = dlc};
    memcpy(f.data, payload, sizeof f.data);
    vcu_e2e_seal(f.id, f.data, f.dlc, (uint8_t)(vcu.tx_counter[msg] & 0x0Fu));
    vcu.tx_counter[msg] = (uint8_t)((vcu.tx_counter[msg] + 1u) & 0x0Fu);
    (void)hal_can_send(&f);
}

/* The friction brake of the stop command: the whole brake demand, by friction alone,
 * and never less than the last request. The stop command removes the regenerative
 * torque, so keeping only the last friction request would brake less than the driver
 * asks whenever regeneration was part of the braking. The core's own safe stop
 * (entered here as if the drive motor were lost, from the last inputs) gives exactly
 * that: friction = brake pedal demand, the held value if the pedal frame was lost.
 * With the pedal released it is 0, as before: a moving bus is not braked unasked
 * (standing passengers), and at standstill the last request is held. */
static uint16_t stop_brake_daNm(const vcu_outputs_t *last)
{
    vcu_inputs_t in = vcu.rx_in;
    in.valid = (uint16_t)(~last->fault_flags & (uint32_t)VCU_SRC_ALL & ~(uint32_t)VCU_SRC_TM);
    vcu_outputs_t safe;
    if (vcu_step(&vcu, &in, &safe) != VCU_OK) {
        return last->brk_fric_daNm;
    }
    return (safe.brk_fric_daNm > last->brk_fric_daNm) ? safe.brk_fric_daNm : last->brk_fric_daNm;
}

/* Sent once when stopping: the receivers' last command is a safe one. VCU_PtCmd: all
 * torques zero, engine off, clutch open. VCU_AuxCmd: work mode SAFE, no engine speed
 * request, the energy mode as it was (it is state, not a command), and the brake of
 * stop_brake_daNm. Both continue their alive-counter sequence, so a receiver accepts
 * them as the next frame. */
static void send_stop_commands(void)
{
    vcu_outputs_t last;
    (void)vcu_last_outputs(&vcu, &last);
    uint8_t buf[8] = {0};
    const phsb_vcu_ptcmd_t pt = {0};
    phsb_vcu_ptcmd_pack(buf, &pt);
    send_sealed((uint32_t)PHSB_MSG_VCU_PTCMD, (uint16_t)PHSB_VCU_PTCMD_ID, (uint8_t)PHSB_VCU_PTCMD_DLC, buf);
    const phsb_vcu_auxcmd_t aux = {
        .brk_fric_req_daNm = stop_brake_daNm(&last),
        .eng_spd_req_rpm = 0u,
        .energy_mode = last.energy_mode,
        .work_mode = (uint8_t)VCU_WM_SAFE,
        .series_sub = (uint8_t)VCU_SS_NONE,
    };
    memset(buf, 0, sizeof buf);
    phsb_vcu_auxcmd_pack(buf, &aux);
    send_sealed((uint32_t)PHSB_MSG_VCU_AUXCMD, (uint16_t)PHSB_VCU_AUXCMD_ID, (uint8_t)PHSB_VCU_AUXCMD_DLC,
                buf);
}

/* The frames of one task, in the core's order; in lockstep VCU_AuxCmd goes last: the
 * rig takes it as the end of the step's replies, and a frame sent after it (VCU_Status)
 * could reach the bus only after the rig's next RIG_Sync when the scheduler runs the
 * rig first. */
static void send_task_frames(int lockstep)
{
    vcu_frame_t out[VCU_TX_QUEUE_LEN];
    uint32_t n = 0u;
    while ((n < VCU_TX_QUEUE_LEN) && (vcu_tx_pop(&vcu, &out[n]) == 1)) {
        n++;
    }
    for (uint32_t pass = 0u; pass < 2u; pass++) { /* pass 1: the AuxCmd held back in lockstep */
        for (uint32_t i = 0u; i < n; i++) {
            const uint32_t late = ((lockstep != 0) && (out[i].id == (uint16_t)PHSB_VCU_AUXCMD_ID)) ? 1u : 0u;
            if (late == pass) {
                (void)hal_can_send(&out[i]); /* failures counted by the HAL */
            }
        }
    }
}

/* The port's loop of port/vcu_hal.h. Returns 0 when stopped by a signal, EXIT_SOCKET
 * when the interface went away. */
static int run(loop_stats_t *ls, int lockstep)
{
    vcu_frame_t f;
    while (stop_signal == 0) {
        const uint32_t missed = hal_tick_wait();
        if (hal_linux_fatal() != 0) {
            return EXIT_SOCKET;
        }
        if (stop_signal != 0) {
            break;
        }
        /* Before this tick's frames: the periods passed while none were taken. */
        if (missed > 0u) {
            (void)vcu_tick_missed(&vcu, missed);
        }
        uint32_t n = 0u;
        while ((n < RX_BUDGET) && (hal_can_recv(&f) > 0)) { /* < 0: counted by the HAL */
            (void)vcu_rx_frame(&vcu, f.id, f.data, f.dlc);  /* rejections are counted */
            n++;
        }
        if ((n == RX_BUDGET) && (hal_linux_rx_pending() != 0)) {
            ls->rx_deferred++;
        }
        (void)vcu_task_10ms(&vcu); /* initialised: cannot fail */
        send_task_frames(lockstep);
        ls->steps++;
        if (hal_linux_fatal() != 0) {
            return EXIT_SOCKET;
        }
    }
    return 0;
}

static void print_stats(const loop_stats_t *ls, int rt_prio)
{
    vcu_rx_stats_t st;
    (void)vcu_rx_stats(&vcu, &st);
    hal_linux_stats_t hs;
    hal_linux_stats(&hs);
    fprintf(stderr,
            "vcu: stats steps=%lu overruns=%lu rx_frames=%lu tx_frames=%lu tx_errors=%lu rx_errors=%lu "
            "tick_errors=%lu rx_overflow=%lu "
            "rx_deferred=%lu rx_unknown=%lu rx_bad_length=%lu rx_bad_e2e=%lu sched_fifo=%d",
            ls->steps, hs.overruns, hs.rx_frames, hs.tx_frames, hs.tx_errors, hs.rx_errors, hs.tick_errors,
            hs.rx_overflow, ls->rx_deferred, (unsigned long)st.unknown_id, (unsigned long)st.bad_length,
            (unsigned long)st.bad_e2e, rt_prio);
    if (hs.ticks > 0u) {
        fprintf(stderr, " period_err_p50_us=%ld period_err_p99_us=%ld period_err_max_us=%ld", hs.late_p50_us,
                hs.late_p99_us, hs.late_max_us);
    }
    fputc('\n', stderr);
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
    /* The calibration first: a controller that will not run does not touch the bus. */
    const vcu_calib_t *cal = hal_calib_load();
    if (vcu_init(&vcu, cal) != VCU_OK) {
        fprintf(stderr, "vcu: calibration rejected (%s); not starting\n",
                vcu_calib_problem((cal != NULL) ? cal : &vcu_calib_default));
        return EXIT_CALIB;
    }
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
    loop_stats_t ls = {0u, 0u};
    const int code = run(&ls, lockstep);
    if (code != 0) {
        fprintf(stderr, "vcu: stopped after %lu steps: interface %s gone, no stop command could be sent\n",
                ls.steps, iface);
    } else {
        send_stop_commands();
        fprintf(stderr,
                "vcu: stopped by %s after %lu steps; safe commands sent (PtCmd no torque, AuxCmd work mode "
                "SAFE)\n",
                (stop_signal == SIGINT) ? "SIGINT" : "SIGTERM", ls.steps);
    }
    print_stats(&ls, rt_prio);
    hal_linux_close();
    return code;
}
