/* vcu_replay: run the controller core over recorded input vectors.
 *
 * Input: CSV on stdin or a file, header
 *   valid,acc_pedal_pml,brk_pedal_pml,charge_event,veh_spd_c01kmh,tm_spd_rpm,
 *   eng_spd_rpm,tm_trq_mot_max_dNm,tm_trq_gen_max_dNm,isg_trq_mot_max_dNm,
 *   isg_trq_gen_max_dNm,soc_c01pct,p_dis_max_hW,p_chg_max_hW,tm_trq_act_dNm,
 *   isg_trq_act_dNm,eng_trq_act_dNm
 * one 10 ms step per row. Output: one CSV row of commands per step on stdout.
 * The same vectors run on any port (host, emulated MCU) must give the same rows.
 * Exit codes: 0 ok, 1 bad input file, 2 bad usage.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vcu_core.h"

#define N_FIELDS 17

static const char *const header = "valid,acc_pedal_pml,brk_pedal_pml,charge_event,veh_spd_c01kmh,tm_spd_rpm,"
                                  "eng_spd_rpm,tm_trq_mot_max_dNm,tm_trq_gen_max_dNm,isg_trq_mot_max_dNm,"
                                  "isg_trq_gen_max_dNm,soc_c01pct,p_dis_max_hW,p_chg_max_hW,tm_trq_act_dNm,"
                                  "isg_trq_act_dNm,eng_trq_act_dNm";

static int parse_row(char *line, long vals[N_FIELDS])
{
    char *p = line;
    for (int i = 0; i < N_FIELDS; i++) {
        char *end = NULL;
        errno = 0;
        vals[i] = strtol(p, &end, 10);
        if ((end == p) || (errno != 0)) {
            return -1;
        }
        p = end;
        if (i < N_FIELDS - 1) {
            if (*p != ',') {
                return -1;
            }
            p++;
        }
    }
    while ((*p == '\r') || (*p == '\n') || (*p == ' ')) {
        p++;
    }
    return (*p == '\0') ? 0 : -1;
}

static int in_range(long x, long lo, long hi)
{
    return (x >= lo) && (x <= hi);
}

static int to_inputs(const long f[N_FIELDS], vcu_inputs_t *in)
{
    static const long lo[N_FIELDS] = {0, 0, 0, 0, 0, INT16_MIN, INT16_MIN, 0,        0,
                                      0, 0, 0, 0, 0, INT16_MIN, INT16_MIN, INT16_MIN};
    static const long hi[N_FIELDS] = {0xFFFF,    0xFFFF, 0xFFFF,    1,         0xFFFF,   INT16_MAX,
                                      INT16_MAX, 0xFFFF, 0xFFFF,    0xFFFF,    0xFFFF,   0xFFFF,
                                      0xFFFF,    0xFFFF, INT16_MAX, INT16_MAX, INT16_MAX};
    for (int i = 0; i < N_FIELDS; i++) {
        if (!in_range(f[i], lo[i], hi[i])) {
            return -1;
        }
    }
    in->valid = (uint16_t)f[0];
    in->acc_pedal_pml = (uint16_t)f[1];
    in->brk_pedal_pml = (uint16_t)f[2];
    in->charge_event = (uint8_t)f[3];
    in->veh_spd_c01kmh = (uint16_t)f[4];
    in->tm_spd_rpm = (int16_t)f[5];
    in->eng_spd_rpm = (int16_t)f[6];
    in->tm_trq_mot_max_dNm = (uint16_t)f[7];
    in->tm_trq_gen_max_dNm = (uint16_t)f[8];
    in->isg_trq_mot_max_dNm = (uint16_t)f[9];
    in->isg_trq_gen_max_dNm = (uint16_t)f[10];
    in->soc_c01pct = (uint16_t)f[11];
    in->p_dis_max_hW = (uint16_t)f[12];
    in->p_chg_max_hW = (uint16_t)f[13];
    in->tm_trq_act_dNm = (int16_t)f[14];
    in->isg_trq_act_dNm = (int16_t)f[15];
    in->eng_trq_act_dNm = (int16_t)f[16];
    return 0;
}

int main(int argc, char **argv)
{
    if ((argc > 2) || ((argc == 2) && ((strcmp(argv[1], "-h") == 0) || (strcmp(argv[1], "--help") == 0)))) {
        fprintf(stderr, "usage: vcu_replay [INPUT.csv]   (stdin when no file)\ninput header:\n%s\n", header);
        return (argc > 2) ? 2 : 0;
    }
    FILE *fp = stdin;
    if (argc == 2) {
        fp = fopen(argv[1], "r");
        if (fp == NULL) {
            fprintf(stderr, "vcu_replay: cannot open %s: %s\n", argv[1], strerror(errno));
            return 1;
        }
    }
    char line[512];
    if ((fgets(line, sizeof line, fp) == NULL) || (strncmp(line, header, strlen(header)) != 0)) {
        fprintf(stderr, "vcu_replay: line 1: expected the header\n%s\n", header);
        return 1;
    }
    static vcu_t vcu;
    if (vcu_init(&vcu, NULL) != VCU_OK) {
        fprintf(stderr, "vcu_replay: calibration rejected: %s\n", vcu_calib_problem(&vcu_calib_default));
        return 1;
    }
    printf("step,tm_trq_dNm,isg_trq_dNm,eng_trq_dNm,eng_spd_req_rpm,brk_fric_daNm,eng_on,"
           "clutch_closed,energy_mode,work_mode,series_sub,fault_flags,soc_used_c01pct,td_dNm\n");
    unsigned long lineno = 1u;
    unsigned long step = 0u;
    while (fgets(line, sizeof line, fp) != NULL) {
        lineno++;
        long f[N_FIELDS];
        vcu_inputs_t in;
        if ((parse_row(line, f) != 0) || (to_inputs(f, &in) != 0)) {
            fprintf(stderr, "vcu_replay: line %lu: expected %d integers in range\n", lineno, N_FIELDS);
            return 1;
        }
        vcu_outputs_t o;
        (void)vcu_step(&vcu, &in, &o); /* arguments are valid: cannot fail */
        printf("%lu,%d,%d,%d,%u,%u,%u,%u,%u,%u,%u,%lu,%u,%ld\n", step, o.tm_trq_dNm, o.isg_trq_dNm,
               o.eng_trq_dNm, o.eng_spd_req_rpm, o.brk_fric_daNm, o.eng_on, o.clutch_closed, o.energy_mode,
               o.work_mode, o.series_sub, (unsigned long)o.fault_flags, o.soc_used_c01pct, (long)o.td_dNm);
        step++;
    }
    return 0;
}
