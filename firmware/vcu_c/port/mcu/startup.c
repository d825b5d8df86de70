/* Minimal Cortex-M start-up: vector table, .data copy, .bss clear, main. */
#include <stdint.h>

#include "semihost.h"

/* Linker-script symbols, as arrays so that indexing them is well defined. */
extern uint32_t _sidata[], _sdata[], _edata[], _sbss[], _ebss[], _estack[];
int main(void);
void Reset_Handler(void);
void Default_Handler(void);

void Reset_Handler(void)
{
    /* Sizes from the linker's symbols, as word counts (the sections are word-aligned). */
    const uintptr_t n_data = ((uintptr_t)_edata - (uintptr_t)_sdata) / sizeof(uint32_t);
    const uintptr_t n_bss = ((uintptr_t)_ebss - (uintptr_t)_sbss) / sizeof(uint32_t);
    for (uintptr_t i = 0u; i < n_data; i++) {
        _sdata[i] = _sidata[i];
    }
    for (uintptr_t i = 0u; i < n_bss; i++) {
        _sbss[i] = 0u;
    }
    sh_exit(main());
}

void Default_Handler(void)
{
    sh_write0("golden: fault\n");
    sh_exit(3);
}

__attribute__((section(".isr_vector"), used)) static const uintptr_t vectors[16] = {
    (uintptr_t)_estack,
    (uintptr_t)Reset_Handler,
    (uintptr_t)Default_Handler,
    (uintptr_t)Default_Handler,
    (uintptr_t)Default_Handler,
    (uintptr_t)Default_Handler,
    (uintptr_t)Default_Handler,
    0u,
    0u,
    0u,
    0u,
    (uintptr_t)Default_Handler,
    (uintptr_t)Default_Handler,
    0u,
    (uintptr_t)Default_Handler,
    (uintptr_t)Default_Handler,
};
