/* Reset and the vector table of the nRF52832 (Cortex-M4, ARMv7-M B1.5.3): .data copied from
 * flash, .bss zeroed, then main. Only UARTE0's interrupt is used; the rest go to a handler that
 * stops, so a fault shows as a silent node the gateway declares lost. */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);
#include "uarte.h"

void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
    main();
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}

#define D Default_Handler

typedef void (*vector)(void);

/* 16 system exceptions, then the nRF52832's 39 peripheral IDs (PS v1.4, "Peripheral
 * instantiation"); ID 2 is UARTE0_UART0. */
__attribute__((section(".isr_vector"), used)) static const vector VECTORS[16 + 39] = {
    (vector)(uintptr_t)&_estack, Reset_Handler, D, D, D, D, D, D, D, D, D, D, D, D, D, D,
    D, D, UARTE0_UART0_IRQHandler, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D,
    D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D,
};
