/* UARTE0 with EasyDMA. Reception runs without pause into a 256-byte ring in two halves (ENDRX ->
 * STARTRX short; at each RXSTARTED the interrupt points the next transfer at the other half), and
 * a PPI channel counts every received byte on TIMER2, so the main loop knows how many arrived
 * without waiting for a half to fill: a SYNC is seen when its last byte is in. */
#include "uarte.h"

#include "dwm1001.h"
#include "nrf52832.h"

#define RX_RING 256u
#define RX_HALF (RX_RING / 2u)

static uint8_t ring[RX_RING];
static volatile uint32_t next_half; /* which half the DMA takes after the current one */
static uint32_t consumed, counted;
static uint32_t tx_busy;

void UARTE0_UART0_IRQHandler(void)
{
    if (UARTE_EVENTS_RXSTARTED) {
        UARTE_EVENTS_RXSTARTED = 0;
        UARTE_RXD_PTR = (uint32_t)(uintptr_t)(ring + RX_HALF * next_half);
        next_half ^= 1u;
    }
}

void uarte_init(void)
{
    P0_OUTSET = 1u << PIN_UART_TX;
    P0_PIN_CNF(PIN_UART_TX) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_UART_RX) = PIN_CNF_INPUT_CONNECT;
    UARTE_PSEL_TXD = PIN_UART_TX;
    UARTE_PSEL_RXD = PIN_UART_RX;
    UARTE_PSEL_RTS = UARTE_PSEL_DISCONNECTED;
    UARTE_PSEL_CTS = UARTE_PSEL_DISCONNECTED;
    UARTE_BAUDRATE = UARTE_BAUD_921600;
    UARTE_CONFIG = 0; /* 8N1, no flow control */
    UARTE_ENABLE = UARTE_ENABLE_ON;
    /* every RXDRDY counts one on TIMER2 (PPI channel 0) */
    TIMER_MODE(TIMER2_BASE) = TIMER_MODE_COUNTER;
    TIMER_BITMODE(TIMER2_BASE) = TIMER_BITMODE_32;
    TIMER_TASKS_CLEAR(TIMER2_BASE) = 1;
    TIMER_TASKS_START(TIMER2_BASE) = 1;
    PPI_CH_EEP(0) = UARTE_EVENTS_RXDRDY_ADDR;
    PPI_CH_TEP(0) = TIMER2_BASE + 0x008u; /* TASKS_COUNT */
    PPI_CHENSET = 1u << 0;
    UARTE_RXD_PTR = (uint32_t)(uintptr_t)ring;
    UARTE_RXD_MAXCNT = RX_HALF;
    next_half = 1;
    UARTE_SHORTS = UARTE_SHORTS_ENDRX_STARTRX;
    UARTE_INTENSET = UARTE_INT_RXSTARTED;
    NVIC_ISER(0) = 1u << UARTE0_IRQN;
    UARTE_TASKS_STARTRX = 1;
    tx_busy = 0;
}

uint16_t uarte_rx(const uint8_t **data)
{
    /* RXDRDY may precede the byte's DMA write by a few cycles: take only what was counted at the
     * previous call, a main-loop iteration ago */
    uint32_t ready = counted;
    TIMER_TASKS_CAPTURE(TIMER2_BASE, 0) = 1;
    counted = TIMER_CC(TIMER2_BASE, 0);
    if (ready - consumed > RX_RING) {
        consumed = ready - RX_RING; /* the main loop fell a whole ring behind: those bytes are gone */
    }
    uint32_t at = consumed % RX_RING;
    uint32_t n = ready - consumed;
    if (n > RX_RING - at) {
        n = RX_RING - at;
    }
    *data = ring + at;
    consumed += n;
    return (uint16_t)n;
}

int uarte_tx_idle(uint16_t *sent)
{
    *sent = 0;
    if (!tx_busy) {
        return 1;
    }
    if (!UARTE_EVENTS_ENDTX) {
        return 0;
    }
    UARTE_EVENTS_ENDTX = 0;
    *sent = (uint16_t)UARTE_TXD_AMOUNT;
    tx_busy = 0;
    return 1;
}

void uarte_tx(const uint8_t *data, uint16_t len)
{
    if (len > UARTE_MAXCNT) {
        len = UARTE_MAXCNT;
    }
    UARTE_TXD_PTR = (uint32_t)(uintptr_t)data; /* the outbox is in RAM, as EasyDMA needs */
    UARTE_TXD_MAXCNT = len;
    UARTE_EVENTS_ENDTX = 0;
    UARTE_TASKS_STARTTX = 1;
    tx_busy = 1;
}
