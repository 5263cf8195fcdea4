/* node/board.h on the DWM1001: TIMER1 as the microsecond clock, SPIM1 with a GPIO chip select to
 * the DW1000, its RSTn and IRQ lines (GPIOTE channel 0). */
#include "board.h"

#include "dwm1001.h"
#include "nrf52832.h"
#include "radio.h"

/* EasyDMA reads only RAM: the zeros sent while reading come from here (ORC covers MAXCNT 0). */
static uint8_t scratch[SPIM_MAXCNT];

void board_clock_init(void)
{
    CLOCK_EVENTS_HFCLKSTARTED = 0;
    CLOCK_TASKS_HFCLKSTART = 1; /* the 32 MHz crystal: TIMER and UARTE within its 40 ppm */
    while (!CLOCK_EVENTS_HFCLKSTARTED) {
    }
    TIMER_MODE(TIMER1_BASE) = TIMER_MODE_TIMER;
    TIMER_BITMODE(TIMER1_BASE) = TIMER_BITMODE_32;
    TIMER_PRESCALER(TIMER1_BASE) = TIMER_PRESCALER_1MHZ;
    TIMER_TASKS_CLEAR(TIMER1_BASE) = 1;
    TIMER_TASKS_START(TIMER1_BASE) = 1;
}

uint32_t board_now_us(void)
{
    TIMER_TASKS_CAPTURE(TIMER1_BASE, 0) = 1;
    return TIMER_CC(TIMER1_BASE, 0);
}

void board_delay_us(uint32_t us)
{
    uint32_t t0 = board_now_us();
    while (board_now_us() - t0 < us) {
    }
}

void board_spi_init(int fast)
{
    SPIM_ENABLE = 0;
    P0_OUTSET = 1u << PIN_DW_CS;
    P0_PIN_CNF(PIN_DW_CS) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_DW_SCK) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_DW_MOSI) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_DW_MISO) = PIN_CNF_INPUT_CONNECT;
    SPIM_PSEL_SCK = PIN_DW_SCK;
    SPIM_PSEL_MOSI = PIN_DW_MOSI;
    SPIM_PSEL_MISO = PIN_DW_MISO;
    /* DW1000 datasheet: at most 3 MHz until the PLL locks (INIT state), 20 MHz after; SPIM1 tops at 8 */
    SPIM_FREQUENCY = fast ? SPIM_FREQ_8M : SPIM_FREQ_2M;
    SPIM_CONFIG = 0; /* SPI mode 0, MSB first: the DW1000's default (user manual 2.2.1.1) */
    SPIM_ORC = 0;
    SPIM_ENABLE = SPIM_ENABLE_ON;
    /* the IRQ line: GPIOTE event on its rising edge; board_dw_irq also reads its level */
    P0_PIN_CNF(PIN_DW_IRQ) = PIN_CNF_INPUT_CONNECT;
    GPIOTE_CONFIG(0) = GPIOTE_CONFIG_EVENT | (PIN_DW_IRQ << GPIOTE_CONFIG_PSEL_SHIFT) | GPIOTE_CONFIG_LOTOHI;
}

void board_spi_begin(void)
{
    P0_OUTCLR = 1u << PIN_DW_CS;
}

void board_spi_xfer(const uint8_t *tx, uint8_t *rx, size_t n)
{
    while (n > 0) {
        size_t chunk = n > SPIM_MAXCNT ? SPIM_MAXCNT : n;
        if (n - chunk == 1) {
            chunk--; /* errata 58: never leave a 1-byte transfer for last */
        }
        SPIM_TXD_PTR = (uint32_t)(uintptr_t)(tx ? tx : scratch);
        SPIM_TXD_MAXCNT = tx ? chunk : 0u;
        SPIM_RXD_PTR = (uint32_t)(uintptr_t)(rx ? rx : scratch);
        SPIM_RXD_MAXCNT = chunk;
        SPIM_EVENTS_END = 0;
        SPIM_TASKS_START = 1;
        while (!SPIM_EVENTS_END) {
        }
        if (tx) {
            tx += chunk;
        }
        if (rx) {
            rx += chunk;
        }
        n -= chunk;
    }
}

void board_spi_end(void)
{
    P0_OUTSET = 1u << PIN_DW_CS;
}

void board_dw_reset(void)
{
    /* RSTn is driven low, then released, never driven high (DW1000 datasheet, RSTn) */
    P0_OUTCLR = 1u << PIN_DW_RST;
    P0_PIN_CNF(PIN_DW_RST) = PIN_CNF_OUTPUT;
    board_delay_us(10);
    P0_PIN_CNF(PIN_DW_RST) = PIN_CNF_INPUT_DISCONNECT;
    board_delay_us(5000); /* the crystal and the INIT state (user manual 2.4) */
}

int board_dw_irq(void)
{
    GPIOTE_EVENTS_IN(0) = 0;
    return (int)((P0_IN >> PIN_DW_IRQ) & 1u);
}

void board_air_expect(const struct radio_expect *expect)
{
    (void)expect; /* a real receiver hears the air */
}
