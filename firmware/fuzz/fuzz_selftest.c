/* Proof that the harness's checks can fail: every rule check is made to see a
 * deliberately wrong command (or a wrong view of the inputs) and must report that
 * rule, while the untouched runs of the seed files (recorded CCBC driving) must
 * report nothing. The faulted runs add generated drives, which reach what the seeds
 * do not (a reset with the pedal down, an accelerator out of range). The clean run
 * leaves the generated drives to the fuzzers: what they find there is a finding in
 * the core, not a defect of the checks. Exit status 0 only when every fault was
 * caught and the clean run was clean. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_vcu.h"

#define GEN_DRIVES 24u
#define GEN_TASKS  400u

static const uint32_t expected[FZ_T_COUNT] = {0u,      FZ_V_R1,   FZ_V_R2,          FZ_V_R3,
                                              FZ_V_R4, FZ_V_R5,   FZ_V_R6,          FZ_V_R7,
                                              FZ_V_R8, FZ_V_SAFE, FZ_V_SUPERVISION, FZ_V_TX};

static const char *const tamper_names[FZ_T_COUNT] = {"none", "R1", "R2", "R3",        "R4",          "R5",
                                                     "R6",   "R7", "R8", "SAFE_STOP", "supervision", "tx"};

static unsigned char *read_file(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        return NULL;
    }
    size_t cap = 4096u, n = 0u;
    unsigned char *buf = malloc(cap);
    size_t got;
    while ((buf != NULL) && ((got = fread(buf + n, 1u, cap - n, f)) > 0u)) {
        n += got;
        if (n == cap) {
            unsigned char *bigger = realloc(buf, cap * 2u);
            if (bigger == NULL) {
                free(buf);
                buf = NULL;
                break;
            }
            buf = bigger;
            cap *= 2u;
        }
    }
    fclose(f);
    *len = n;
    return buf;
}

/* All seeds and generated drives with one fault: the FZ_V_* bits reported. */
static uint32_t run_all(fz_tamper_t t, int nfiles, char **files, uint32_t *tasks)
{
    static fz_ctx_t c;
    uint32_t found = 0u;
    for (int i = 0; i < nfiles; i++) {
        size_t len = 0u;
        unsigned char *data = read_file(files[i], &len);
        if (data == NULL) {
            fprintf(stderr, "fuzz_selftest: cannot read %s\n", files[i]);
            exit(2);
        }
        fz_ctx_open(&c, NULL);
        c.abort_on_violation = 0u;
        c.verbose = (uint8_t)((t == FZ_T_NONE) ? 1u : 0u); /* a clean run that reports is a bug */
        c.tamper = t;
        (void)fz_reset(&c);
        fz_run_ops(&c, data, len);
        found |= c.found;
        *tasks += c.m.tasks;
        fz_ctx_close(&c);
        free(data);
    }
    for (uint32_t s = 1u; (t != FZ_T_NONE) && (s <= GEN_DRIVES); s++) {
        fz_ctx_open(&c, NULL);
        c.abort_on_violation = 0u;
        c.verbose = (uint8_t)((t == FZ_T_NONE) ? 1u : 0u);
        c.tamper = t;
        (void)fz_reset(&c);
        fz_generated_drive(&c, s * 2654435761u, GEN_TASKS);
        found |= c.found;
        *tasks += c.m.tasks;
        fz_ctx_close(&c);
    }
    return found;
}

int main(int argc, char **argv)
{
    int failures = 0;
    for (int t = 0; t < (int)FZ_T_COUNT; t++) {
        uint32_t tasks = 0u;
        const uint32_t found = run_all((fz_tamper_t)t, argc - 1, argv + 1, &tasks);
        const int ok = (t == 0) ? (found == 0u) : ((found & expected[t]) != 0u);
        printf("  fault %-12s %6u tasks: reported", tamper_names[t], (unsigned)tasks);
        if (found == 0u) {
            printf(" nothing");
        }
        for (uint32_t b = 0u; b < FZ_V_COUNT; b++) {
            if ((found & (1u << b)) != 0u) {
                printf(" [%s]", fz_violation_name(b));
            }
        }
        printf(" -> %s\n", ok ? "ok" : "FAIL");
        failures += ok ? 0 : 1;
    }
    if (failures != 0) {
        printf("fuzz_selftest: %d check(s) did not behave\n", failures);
        return 1;
    }
    printf("fuzz_selftest: every rule check caught its fault; clean runs clean\n");
    return 0;
}
