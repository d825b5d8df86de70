/* Proof that fuzz_safety's oracle can fail, check by check, and that the seeds are
 * clean:
 *  - the seeds (seeds/safety/: hand-made drives) must report nothing;
 *  - the seeds and a set of generated inputs are run once untouched (the baseline:
 *    generated inputs may meet the core's open findings) and once per check with a
 *    deliberate fault that makes the checked copy of the command (or of what rx
 *    returned, or of the calibration) wrong in the way that check forbids; each check
 *    must report more often than in the baseline;
 *  - files after --findings (findings/: reproducers of open findings) are replayed for
 *    information only: which checks they still break.
 * Exit status 0 only when the seeds are clean and every check caught its fault.
 *
 *   fuzz_safety_selftest SEED... [--findings FILE...]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_safety.h"

#define GEN_INPUTS 400u
#define GEN_STEPS  40u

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

static uint32_t rng_next(uint32_t *s)
{
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return x;
}

typedef struct {
    unsigned char *data;
    size_t len;
} input_t;

/* One input through a fresh layer and oracle; the counts per check add up in count[]. */
static uint32_t run_one(uint32_t tamper, uint8_t verbose, const input_t *x, uint32_t count[FS_C_COUNT],
                        uint32_t *steps)
{
    static fs_ctx_t c;
    c.tamper = tamper;
    fs_open(&c, NULL);
    c.abort_on_violation = 0u;
    c.verbose = verbose;
    fs_run(&c, x->data, x->len);
    for (uint32_t k = 0u; k < FS_C_COUNT; k++) {
        count[k] += c.count[k];
    }
    *steps += c.step;
    return c.found;
}

static void print_found(uint32_t found)
{
    if (found == 0u) {
        printf(" nothing");
    }
    for (uint32_t k = 0u; k < FS_C_COUNT; k++) {
        if ((found & (1u << k)) != 0u) {
            printf(" [%s]", fs_check_name(k));
        }
    }
}

int main(int argc, char **argv)
{
    int nseeds = 0;
    while ((1 + nseeds < argc) && (strcmp(argv[1 + nseeds], "--findings") != 0)) {
        nseeds++;
    }
    const int first_finding = 1 + nseeds + 1;
    const size_t n = (size_t)nseeds + GEN_INPUTS;
    input_t *in = calloc(n, sizeof *in);
    if ((in == NULL) || (nseeds == 0)) {
        fprintf(stderr, "usage: fuzz_safety_selftest SEED... [--findings FILE...]\n");
        return 2;
    }
    for (int i = 0; i < nseeds; i++) {
        in[i].data = read_file(argv[1 + i], &in[i].len);
        if (in[i].data == NULL) {
            fprintf(stderr, "fuzz_safety_selftest: cannot read %s\n", argv[1 + i]);
            return 2;
        }
    }
    uint32_t s = 0x2545F491u;
    for (size_t i = (size_t)nseeds; i < n; i++) {
        in[i].len = 1u + GEN_STEPS * FS_STEP_LEN;
        in[i].data = malloc(in[i].len);
        if (in[i].data == NULL) {
            return 2;
        }
        for (size_t b = 0u; b < in[i].len; b++) {
            in[i].data[b] = (unsigned char)(rng_next(&s) >> 24);
        }
    }
    int failures = 0;

    /* the seeds, clean */
    uint32_t count[FS_C_COUNT] = {0};
    uint32_t steps = 0u, found = 0u;
    for (int i = 0; i < nseeds; i++) {
        const uint32_t f = run_one(0u, 1u, &in[i], count, &steps);
        if (f != 0u) {
            printf("  seed %s:", argv[1 + i]);
            print_found(f);
            printf("\n");
        }
        found |= f;
    }
    printf("  %d seed(s), %u steps, untouched: reported", nseeds, (unsigned)steps);
    print_found(found);
    printf(" -> %s\n", (found == 0u) ? "ok" : "FAIL");
    failures += (found == 0u) ? 0 : 1;

    /* the baseline, then one fault per check */
    uint32_t base[FS_C_COUNT] = {0};
    steps = 0u;
    for (size_t i = 0u; i < n; i++) {
        (void)run_one(0u, 0u, &in[i], base, &steps);
    }
    printf("  baseline: %u inputs (%d seeds, %u generated), %u steps:", (unsigned)n, nseeds, GEN_INPUTS,
           (unsigned)steps);
    for (uint32_t k = 0u; k < FS_C_COUNT; k++) {
        if (base[k] != 0u) {
            printf(" %s %u", fs_check_name(k), (unsigned)base[k]);
        }
    }
    printf("%s\n", (steps == 0u) ? " no steps" : "");
    for (uint32_t k = 0u; k < FS_C_COUNT; k++) {
        uint32_t t[FS_C_COUNT] = {0};
        uint32_t tsteps = 0u;
        for (size_t i = 0u; i < n; i++) {
            (void)run_one(1u + k, 0u, &in[i], t, &tsteps);
        }
        const int ok = (t[k] > base[k]);
        printf("  fault %-9s: %-9s reported %6u times (baseline %u) -> %s\n", fs_check_name(k),
               fs_check_name(k), (unsigned)t[k], (unsigned)base[k], ok ? "ok" : "FAIL");
        failures += ok ? 0 : 1;
    }

    /* open findings, for information */
    for (int i = first_finding; i < argc; i++) {
        input_t x;
        x.data = read_file(argv[i], &x.len);
        if (x.data == NULL) {
            fprintf(stderr, "fuzz_safety_selftest: cannot read %s\n", argv[i]);
            return 2;
        }
        uint32_t fc[FS_C_COUNT] = {0};
        uint32_t fsteps = 0u;
        const uint32_t f = run_one(0u, 0u, &x, fc, &fsteps);
        printf("  finding %s:%s", argv[i],
               (f != 0u) ? " still breaks" : " passes now (fixed? move it to the seeds)");
        if (f != 0u) {
            print_found(f);
        }
        printf("\n");
        free(x.data);
    }
    for (size_t i = 0u; i < n; i++) {
        free(in[i].data);
    }
    free(in);
    if (failures != 0) {
        printf("fuzz_safety_selftest: %d check(s) did not behave\n", failures);
        return 1;
    }
    printf("fuzz_safety_selftest: every check caught its fault; the seeds are clean\n");
    return 0;
}
