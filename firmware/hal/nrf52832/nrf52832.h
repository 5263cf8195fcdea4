/* The few nRF52832 peripherals the node uses, written from the nRF52832 Product Specification
 * v1.4 (Nordic Semiconductor, 2017): each peripheral's base address (chapter "Memory", the
 * instantiation table) and the register offsets of its "Registers" table. No vendor SDK. */
#ifndef NRF52832_H
#define NRF52832_H

#include <stdint.h>

#define NRF_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* CLOCK (chapter CLOCK - Clock control): the 64 MHz crystal for an accurate HFCLK */
#define CLOCK_BASE 0x40000000u
#define CLOCK_TASKS_HFCLKSTART NRF_REG(CLOCK_BASE + 0x000u)
#define CLOCK_EVENTS_HFCLKSTARTED NRF_REG(CLOCK_BASE + 0x100u)

/* GPIO P0 (chapter GPIO - General purpose input/output) */
#define P0_BASE 0x50000000u
#define P0_OUTSET NRF_REG(P0_BASE + 0x508u)
#define P0_OUTCLR NRF_REG(P0_BASE + 0x50Cu)
#define P0_IN NRF_REG(P0_BASE + 0x510u)
#define P0_DIRSET NRF_REG(P0_BASE + 0x518u)
#define P0_DIRCLR NRF_REG(P0_BASE + 0x51Cu)
#define P0_PIN_CNF(n) NRF_REG(P0_BASE + 0x700u + 4u * (n))
#define PIN_CNF_OUTPUT 0x1u
#define PIN_CNF_INPUT_CONNECT 0x0u    /* DIR input, INPUT connected, no pull */
#define PIN_CNF_INPUT_DISCONNECT 0x2u /* the pin released */

/* GPIOTE (chapter GPIOTE - GPIO tasks and events) */
#define GPIOTE_BASE 0x40006000u
#define GPIOTE_EVENTS_IN(n) NRF_REG(GPIOTE_BASE + 0x100u + 4u * (n))
#define GPIOTE_CONFIG(n) NRF_REG(GPIOTE_BASE + 0x510u + 4u * (n))
#define GPIOTE_CONFIG_EVENT 0x1u
#define GPIOTE_CONFIG_PSEL_SHIFT 8u
#define GPIOTE_CONFIG_LOTOHI (1u << 16)

/* TIMER (chapter TIMER - Timer/counter) */
#define TIMER1_BASE 0x40009000u
#define TIMER2_BASE 0x4000A000u
#define TIMER_TASKS_START(b) NRF_REG((b) + 0x000u)
#define TIMER_TASKS_COUNT(b) NRF_REG((b) + 0x008u)
#define TIMER_TASKS_CLEAR(b) NRF_REG((b) + 0x00Cu)
#define TIMER_TASKS_CAPTURE(b, n) NRF_REG((b) + 0x040u + 4u * (n))
#define TIMER_MODE(b) NRF_REG((b) + 0x504u)
#define TIMER_BITMODE(b) NRF_REG((b) + 0x508u)
#define TIMER_PRESCALER(b) NRF_REG((b) + 0x510u)
#define TIMER_CC(b, n) NRF_REG((b) + 0x540u + 4u * (n))
#define TIMER_MODE_TIMER 0u
#define TIMER_MODE_COUNTER 2u /* LowPowerCounter */
#define TIMER_BITMODE_32 3u
#define TIMER_PRESCALER_1MHZ 4u /* 16 MHz / 2^4 */

/* SPIM (chapter SPIM - Serial peripheral interface master with EasyDMA); SPIM1 */
#define SPIM1_BASE 0x40004000u
#define SPIM_TASKS_START NRF_REG(SPIM1_BASE + 0x010u)
#define SPIM_EVENTS_END NRF_REG(SPIM1_BASE + 0x118u)
#define SPIM_ENABLE NRF_REG(SPIM1_BASE + 0x500u)
#define SPIM_PSEL_SCK NRF_REG(SPIM1_BASE + 0x508u)
#define SPIM_PSEL_MOSI NRF_REG(SPIM1_BASE + 0x50Cu)
#define SPIM_PSEL_MISO NRF_REG(SPIM1_BASE + 0x510u)
#define SPIM_FREQUENCY NRF_REG(SPIM1_BASE + 0x524u)
#define SPIM_RXD_PTR NRF_REG(SPIM1_BASE + 0x534u)
#define SPIM_RXD_MAXCNT NRF_REG(SPIM1_BASE + 0x538u)
#define SPIM_TXD_PTR NRF_REG(SPIM1_BASE + 0x544u)
#define SPIM_TXD_MAXCNT NRF_REG(SPIM1_BASE + 0x548u)
#define SPIM_CONFIG NRF_REG(SPIM1_BASE + 0x554u)
#define SPIM_ORC NRF_REG(SPIM1_BASE + 0x5C0u)
#define SPIM_ENABLE_ON 7u
#define SPIM_FREQ_2M 0x20000000u
#define SPIM_FREQ_8M 0x80000000u
#define SPIM_MAXCNT 255u /* EasyDMA MAXCNT is 8 bits on the nRF52832 */

/* UARTE (chapter UARTE - Universal asynchronous receiver/transmitter with EasyDMA); UARTE0 */
#define UARTE0_BASE 0x40002000u
#define UARTE0_IRQN 2u
#define UARTE_TASKS_STARTRX NRF_REG(UARTE0_BASE + 0x000u)
#define UARTE_TASKS_STARTTX NRF_REG(UARTE0_BASE + 0x008u)
#define UARTE_EVENTS_RXDRDY_ADDR (UARTE0_BASE + 0x108u)
#define UARTE_EVENTS_ENDRX NRF_REG(UARTE0_BASE + 0x110u)
#define UARTE_EVENTS_ENDTX NRF_REG(UARTE0_BASE + 0x120u)
#define UARTE_EVENTS_ERROR NRF_REG(UARTE0_BASE + 0x124u)
#define UARTE_EVENTS_RXSTARTED NRF_REG(UARTE0_BASE + 0x14Cu)
#define UARTE_SHORTS NRF_REG(UARTE0_BASE + 0x200u)
#define UARTE_INTENSET NRF_REG(UARTE0_BASE + 0x304u)
#define UARTE_ERRORSRC NRF_REG(UARTE0_BASE + 0x480u)
#define UARTE_ENABLE NRF_REG(UARTE0_BASE + 0x500u)
#define UARTE_PSEL_RTS NRF_REG(UARTE0_BASE + 0x508u)
#define UARTE_PSEL_TXD NRF_REG(UARTE0_BASE + 0x50Cu)
#define UARTE_PSEL_CTS NRF_REG(UARTE0_BASE + 0x510u)
#define UARTE_PSEL_RXD NRF_REG(UARTE0_BASE + 0x514u)
#define UARTE_BAUDRATE NRF_REG(UARTE0_BASE + 0x524u)
#define UARTE_RXD_PTR NRF_REG(UARTE0_BASE + 0x534u)
#define UARTE_RXD_MAXCNT NRF_REG(UARTE0_BASE + 0x538u)
#define UARTE_TXD_PTR NRF_REG(UARTE0_BASE + 0x544u)
#define UARTE_TXD_MAXCNT NRF_REG(UARTE0_BASE + 0x548u)
#define UARTE_TXD_AMOUNT NRF_REG(UARTE0_BASE + 0x54Cu)
#define UARTE_CONFIG NRF_REG(UARTE0_BASE + 0x56Cu)
#define UARTE_ENABLE_ON 8u
#define UARTE_SHORTS_ENDRX_STARTRX (1u << 5)
#define UARTE_INT_RXSTARTED (1u << 19)
#define UARTE_BAUD_921600 0x0EBED000u /* actual 941,176 baud, within 2.2 % */
#define UARTE_PSEL_DISCONNECTED 0xFFFFFFFFu
#define UARTE_MAXCNT 255u

/* PPI (chapter PPI - Programmable peripheral interconnect) */
#define PPI_BASE 0x4001F000u
#define PPI_CHENSET NRF_REG(PPI_BASE + 0x504u)
#define PPI_CH_EEP(n) NRF_REG(PPI_BASE + 0x510u + 8u * (n))
#define PPI_CH_TEP(n) NRF_REG(PPI_BASE + 0x514u + 8u * (n))

/* UICR (chapter UICR - User information configuration registers): CUSTOMER[n], written at
 * bring-up with the node's id and role (firmware/README.md) */
#define UICR_CUSTOMER(n) NRF_REG(0x10001080u + 4u * (n))
#define UICR_ERASED 0xFFFFFFFFu

/* Cortex-M4 NVIC (ARMv7-M Architecture Reference Manual, B3.4) */
#define NVIC_ISER(n) NRF_REG(0xE000E100u + 4u * (n))

#endif
