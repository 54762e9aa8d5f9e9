/* Start-up code for the QEMU mps2-an386 board (Cortex-M4F): vector table and reset handler.
 * The reset handler enables the FPU before any float instruction, copies .data from flash,
 * zeroes .bss and runs the C library's initialisers, then calls main() and exits with its
 * status (through semihosting, QEMU's exit status). */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void __libc_init_array(void);
extern int main(void);
extern void exit(int status);

void Reset_Handler(void);
void Default_Handler(void);
void _init(void);
void _fini(void);

void Default_Handler(void) { for (;;) { } }
/* With -nostartfiles, newlib's __libc_init_array still calls these. */
void _init(void) { }
void _fini(void) { }

__attribute__((section(".isr_vector"), used))
static void (*const vector_table[16])(void) = {
    (void (*)(void))(&_estack), Reset_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0,
    Default_Handler, Default_Handler, 0, Default_Handler, Default_Handler,
};

void Reset_Handler(void) {
    volatile uint32_t *cpacr = (volatile uint32_t *)0xE000ED88u;
    uint32_t *src = &_sidata, *dst = &_sdata;
    *cpacr |= 0xFu << 20;                 /* CP10, CP11 full access: the FPU */
    __asm volatile ("dsb\n\tisb");
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    __libc_init_array();
    exit(main());
}
