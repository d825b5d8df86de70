/* Semihosting calls: r0 = operation, r1 = pointer to the argument block, BKPT 0xAB. */
#include "semihost.h"

#define SYS_OPEN                     0x01u
#define SYS_CLOSE                    0x02u
#define SYS_WRITE0                   0x04u
#define SYS_WRITE                    0x05u
#define SYS_READ                     0x06u
#define SYS_EXIT                     0x18u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define ADP_STOPPED_RUN_TIME_ERROR   0x20023u

static uint32_t sh_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static uint32_t str_len(const char *s)
{
    uint32_t n = 0u;
    while (s[n] != '\0') {
        n++;
    }
    return n;
}

int32_t sh_open(const char *path, uint32_t mode)
{
    const uint32_t arg[3] = {(uint32_t)path, mode, str_len(path)};
    return (int32_t)sh_call(SYS_OPEN, arg);
}

int32_t sh_close(int32_t fd)
{
    const uint32_t arg[1] = {(uint32_t)fd};
    return (int32_t)sh_call(SYS_CLOSE, arg);
}

uint32_t sh_read(int32_t fd, uint8_t *buf, uint32_t n)
{
    const uint32_t arg[3] = {(uint32_t)fd, (uint32_t)buf, n};
    return sh_call(SYS_READ, arg);
}

uint32_t sh_write(int32_t fd, const uint8_t *buf, uint32_t n)
{
    const uint32_t arg[3] = {(uint32_t)fd, (uint32_t)buf, n};
    return sh_call(SYS_WRITE, arg);
}

void sh_write0(const char *s)
{
    (void)sh_call(SYS_WRITE0, s);
}

void sh_exit(int32_t code)
{
    /* AArch32 SYS_EXIT takes the reason itself in r1: "application exit" for success,
     * "run-time error" otherwise (QEMU exits 0 and 1). */
    const uint32_t reason = (code == 0) ? ADP_STOPPED_APPLICATION_EXIT : ADP_STOPPED_RUN_TIME_ERROR;
    (void)sh_call(SYS_EXIT, (const void *)reason);
    for (;;) {
    }
}
