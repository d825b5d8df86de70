/* ARM semihosting (the debugger's, or QEMU's, file and console services). */
#ifndef SEMIHOST_H
#define SEMIHOST_H

#include <stdint.h>

int32_t sh_open(const char *path, uint32_t mode); /* mode: 1 = "rb", 5 = "wb" */
int32_t sh_close(int32_t fd);
uint32_t sh_read(int32_t fd, uint8_t *buf, uint32_t n);        /* bytes NOT read */
uint32_t sh_write(int32_t fd, const uint8_t *buf, uint32_t n); /* bytes NOT written */
void sh_write0(const char *s);
void sh_exit(int32_t code);

#endif /* SEMIHOST_H */
