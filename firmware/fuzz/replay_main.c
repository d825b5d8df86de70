/* Runs a libFuzzer entry point over files, without libFuzzer: the replay binaries
 * are built with the full UBSan runtime (the fuzzing binaries trap on UB for speed,
 * which says only "deadly signal"), so replaying a reproducer names the check and
 * the line. Usage: fuzz_frames_replay FILE... (each file is one input). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int main(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        FILE *f = fopen(argv[i], "rb");
        if (f == NULL) {
            fprintf(stderr, "replay: cannot open %s\n", argv[i]);
            return 2;
        }
        uint8_t *buf = NULL;
        size_t len = 0u, cap = 0u, got = 0u;
        do {
            if (len == cap) {
                cap = (cap == 0u) ? 4096u : cap * 2u;
                uint8_t *bigger = realloc(buf, cap);
                if (bigger == NULL) {
                    free(buf);
                    fclose(f);
                    return 2;
                }
                buf = bigger;
            }
            got = fread(buf + len, 1u, cap - len, f);
            len += got;
        } while (got > 0u);
        fclose(f);
        fprintf(stderr, "replay: %s (%zu bytes)\n", argv[i], len);
        (void)LLVMFuzzerTestOneInput(buf, len);
        free(buf);
    }
    fprintf(stderr, "replay: %d input(s), no violation\n", argc - 1);
    return 0;
}
