/* MCU side of the golden-vector runner (QEMU mps2-an386, Cortex-M4): semihosting
 * files, SysTick as the cycle counter (with QEMU's -icount it counts instructions). */
#include <stdint.h>

#include "golden_io.h"
#include "golden_run.h"
#include "semihost.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static int32_t in_fd = -1;
static int32_t out_fd = -1;

int32_t golden_open(const char *in_path, const char *out_path)
{
    in_fd = sh_open(in_path, 1u);
    out_fd = sh_open(out_path, 5u);
    return ((in_fd >= 0) && (out_fd >= 0)) ? 0 : 1;
}

uint32_t golden_read(uint8_t *buf, uint32_t n)
{
    return n - sh_read(in_fd, buf, n);
}

int32_t golden_write(const uint8_t *buf, uint32_t n)
{
    return (sh_write(out_fd, buf, n) == 0u) ? 0 : 1;
}

void golden_close(void)
{
    (void)sh_close(in_fd);
    (void)sh_close(out_fd);
}

/* SysTick counts down; golden_run takes (before - after). 24 bits wide. */
uint32_t golden_cycles(void)
{
    return SYST_CVR & 0x00FFFFFFu;
}

void golden_log(const char *msg)
{
    sh_write0(msg);
}

/* Ticks taken by a loop of exactly 2 x CALIB_LOOPS instructions (subs + bne), so the
 * rig can turn ticks into instructions without assuming the clock ratio. */
#define CALIB_LOOPS 100000u

static uint32_t calibrate(void)
{
    uint32_t n = CALIB_LOOPS;
    const uint32_t c0 = golden_cycles();
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    const uint32_t c1 = golden_cycles();
    return (c0 - c1) & 0x00FFFFFFu;
}

static void log_u32(const char *label, uint32_t v)
{
    char digits[12];
    uint32_t i = sizeof digits - 1u;
    digits[i] = '\0';
    digits[--i] = '\n';
    do {
        digits[--i] = (char)('0' + (v % 10u));
        v /= 10u;
    } while ((v != 0u) && (i > 0u));
    sh_write0(label);
    sh_write0(&digits[i]);
}

int main(void);
int main(void)
{
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
    log_u32("calib_ticks_200000_instr=", calibrate());
    const int32_t rc = golden_run("inputs.bin", "mcu_out.bin");
    sh_write0((rc == 0) ? "golden: done\n" : "golden: failed\n");
    sh_exit(rc);
    return (int)rc;
}
