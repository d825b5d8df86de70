/* libFuzzer harness (a): the frame path and the 10 ms task with the default
 * calibration. The input is an operation sequence (README.md): frames of any
 * identifier, length and payload (optionally sealed with the right checksum and
 * alive counter), tasks, resets, missed ticks. After every task the harness checks
 * the safety rules from its own model of the inputs and aborts on a violation. */
#include <stddef.h>
#include <stdint.h>

#include "fuzz_vcu.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    /* static: a vcu_t and the model are a few kB; no need to zero them per run twice */
    static fz_ctx_t c;
    fz_ctx_open(&c, NULL);
    (void)fz_reset(&c);
    fz_run_ops(&c, data, size);
    fz_ctx_close(&c);
    return 0;
}
