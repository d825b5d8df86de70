/* Host side of the golden-vector runner: stdio, no cycle counter. */
#include <stdio.h>

#include "golden_io.h"
#include "golden_run.h"

static FILE *in_fp;
static FILE *out_fp;

int32_t golden_open(const char *in_path, const char *out_path)
{
    in_fp = fopen(in_path, "rb");
    out_fp = fopen(out_path, "wb");
    return ((in_fp != NULL) && (out_fp != NULL)) ? 0 : 1;
}

uint32_t golden_read(uint8_t *buf, uint32_t n)
{
    return (uint32_t)fread(buf, 1u, n, in_fp);
}

int32_t golden_write(const uint8_t *buf, uint32_t n)
{
    return (fwrite(buf, 1u, n, out_fp) == n) ? 0 : 1;
}

void golden_close(void)
{
    if (in_fp != NULL) {
        (void)fclose(in_fp);
    }
    if (out_fp != NULL) {
        (void)fclose(out_fp);
    }
}

uint32_t golden_cycles(void)
{
    return 0u;
}

void golden_log(const char *msg)
{
    (void)fputs(msg, stderr);
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        (void)fputs("usage: vcu_golden INPUTS.bin OUTPUTS.bin\n", stderr);
        return 2;
    }
    return (int)golden_run(argv[1], argv[2]);
}
