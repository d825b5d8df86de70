/* A scripted stand-in for hal_linux.c, linked with the real vcu_main.c by
 * tests/test_vcu_program.py: the port's loop runs on this host (no SocketCAN here) and
 * deterministically. Test-only; nothing of it is in the product.
 *
 * VCU_STUB_SCRIPT names a file with one line per tick:
 *     MISSED [term] [gone] [flood:N] [ID:HEX ...]
 * MISSED is what hal_tick_wait returns; term raises SIGTERM in that wait; gone makes
 * the interface vanish (hal_linux_fatal); flood:N queues N more bad DRV_Pedal frames
 * (N < 0: without end); ID:HEX queues a frame. Queued frames not taken wait for the
 * next tick, as in a socket. After the last line the wait raises SIGTERM.
 * The machines follow their commands: TMC_Status, ISG_Status and ECU_Status report as
 * actual torque the last one commanded (re-sealed), so torque monitoring is content.
 * VCU_STUB_CALIB=bad makes hal_calib_load return a calibration with eta_elec_pct 0.
 * On stdout: "tick T missed M" at each wait, "taken T N" frames taken in tick T, and
 * "tx ID HEX" for each frame sent.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hal_linux.h"
#include "vcu_e2e.h"

#define FIFO_LEN 4096u

static FILE *script;
static vcu_frame_t fifo[FIFO_LEN];
static unsigned fifo_head, fifo_len;
static long flood_left;
static unsigned long tick_no;
static unsigned long taken;
static int fatal;
static vcu_calib_t bad_cal;
static phsb_vcu_ptcmd_t last_pt;

int32_t hal_linux_open(const char *iface, hal_clock_t clock, volatile const sig_atomic_t *stop)
{
    (void)iface;
    (void)clock;
    (void)stop;
    const char *path = getenv("VCU_STUB_SCRIPT");
    script = (path != NULL) ? fopen(path, "r") : NULL;
    setvbuf(stdout, NULL, _IOLBF, 0);
    return 0;
}

int32_t hal_can_init(const uint16_t *rx_ids, uint32_t n_ids)
{
    (void)rx_ids;
    (void)n_ids;
    return 0;
}

int32_t hal_can_send(const vcu_frame_t *frame)
{
    if (frame->id == PHSB_VCU_PTCMD_ID) {
        phsb_vcu_ptcmd_unpack(&last_pt, frame->data);
    }
    printf("tx %03X ", (unsigned)frame->id);
    for (unsigned i = 0; i < frame->dlc; i++) {
        printf("%02X", (unsigned)frame->data[i]);
    }
    printf("\n");
    return 0;
}

int32_t hal_can_recv(vcu_frame_t *frame)
{
    if (fifo_len > 0u) {
        *frame = fifo[fifo_head];
        fifo_head = (fifo_head + 1u) % FIFO_LEN;
        fifo_len--;
        taken++;
        return 1;
    }
    if (flood_left != 0) {
        const vcu_frame_t garbage = {.id = 0x110u, .dlc = 5u, .data = {0}};
        *frame = garbage;
        if (flood_left > 0) {
            flood_left--;
        }
        taken++;
        return 1;
    }
    return 0;
}

int32_t hal_linux_rx_pending(void)
{
    return ((fifo_len > 0u) || (flood_left != 0)) ? 1 : 0;
}

int hal_linux_fatal(void)
{
    return fatal;
}

static void follow_commands(vcu_frame_t *f)
{
    if (f->id == PHSB_TMC_STATUS_ID) {
        phsb_tmc_status_t m;
        phsb_tmc_status_unpack(&m, f->data);
        m.tm_trq_act_dNm = last_pt.tm_trq_req_dNm;
        phsb_tmc_status_pack(f->data, &m);
    } else if (f->id == PHSB_ISG_STATUS_ID) {
        phsb_isg_status_t m;
        phsb_isg_status_unpack(&m, f->data);
        m.isg_trq_act_dNm = last_pt.isg_trq_req_dNm;
        phsb_isg_status_pack(f->data, &m);
    } else if (f->id == PHSB_ECU_STATUS_ID) {
        phsb_ecu_status_t m;
        phsb_ecu_status_unpack(&m, f->data);
        m.eng_trq_act_dNm = last_pt.eng_trq_req_dNm;
        phsb_ecu_status_pack(f->data, &m);
    } else {
        return;
    }
    vcu_e2e_seal(f->id, f->data, f->dlc, vcu_e2e_counter(f->data, f->dlc));
}

static void queue_frame(const char *tok)
{
    char *end;
    const unsigned long id = strtoul(tok, &end, 16);
    vcu_frame_t f = {.id = (uint16_t)id, .dlc = 0u};
    const char *hex = end + 1;
    while ((hex[0] != '\0') && (hex[1] != '\0') && (f.dlc < 8u)) {
        const char byte[3] = {hex[0], hex[1], '\0'};
        f.data[f.dlc++] = (uint8_t)strtoul(byte, NULL, 16);
        hex += 2;
    }
    follow_commands(&f);
    if (fifo_len < FIFO_LEN) {
        fifo[(fifo_head + fifo_len) % FIFO_LEN] = f;
        fifo_len++;
    }
}

uint32_t hal_tick_wait(void)
{
    if (tick_no > 0u) {
        printf("taken %lu %lu\n", tick_no - 1u, taken);
    }
    taken = 0u;
    char line[8192];
    if ((script == NULL) || (fgets(line, sizeof line, script) == NULL)) {
        (void)raise(SIGTERM);
        return 0u;
    }
    uint32_t missed = 0u;
    int first = 1;
    for (char *tok = strtok(line, " \n"); tok != NULL; tok = strtok(NULL, " \n")) {
        if (first != 0) {
            missed = (uint32_t)strtoul(tok, NULL, 10);
            first = 0;
        } else if (strcmp(tok, "term") == 0) {
            (void)raise(SIGTERM);
        } else if (strcmp(tok, "gone") == 0) {
            fatal = ENODEV;
        } else if (strncmp(tok, "flood:", 6) == 0) {
            flood_left = strtol(tok + 6, NULL, 10);
        } else {
            queue_frame(tok);
        }
    }
    printf("tick %lu missed %u\n", tick_no, (unsigned)missed);
    tick_no++;
    return missed;
}

uint64_t hal_time_us(void)
{
    return (uint64_t)tick_no * 10000u;
}

const vcu_calib_t *hal_calib_load(void)
{
    const char *c = getenv("VCU_STUB_CALIB");
    if ((c != NULL) && (strcmp(c, "bad") == 0)) {
        bad_cal = vcu_calib_default;
        bad_cal.eta_elec_pct = 0u;
        return &bad_cal;
    }
    return NULL;
}

void hal_linux_stats(hal_linux_stats_t *out)
{
    memset(out, 0, sizeof *out);
}

void hal_linux_close(void)
{
}
