/* The I/O a golden-vector runner needs; each platform provides it (host: stdio,
 * MCU: semihosting). Records are little-endian, explicitly serialised, so the files
 * mean the same on every target. */
#ifndef GOLDEN_IO_H
#define GOLDEN_IO_H

#include <stdint.h>

/* Open the input and output files; non-zero on failure. */
int32_t golden_open(const char *in_path, const char *out_path);
/* Read exactly n bytes; the count read (less at end of file). */
uint32_t golden_read(uint8_t *buf, uint32_t n);
/* Write n bytes; non-zero on failure. */
int32_t golden_write(const uint8_t *buf, uint32_t n);
void golden_close(void);
/* A free-running cycle counter (0 where the platform has none). */
uint32_t golden_cycles(void);
void golden_log(const char *msg);

#endif /* GOLDEN_IO_H */
