#ifndef GOLDEN_RUN_H
#define GOLDEN_RUN_H

#include <stdint.h>

/* Run the core over every input record; 0 on success. */
int32_t golden_run(const char *in_path, const char *out_path);

#endif /* GOLDEN_RUN_H */
