/* node/board.h on a POSIX host: the DW1000 is the register-level model. */
#define _POSIX_C_SOURCE 200809L
#include "board_host.h"

#include <time.h>

#include "board.h"
#include "dw1000_model.h"

static uint64_t *fake_ns;

void board_host_fake_clock(uint64_t *ns)
{
    fake_ns = ns;
}

uint64_t board_host_now_ns(void)
{
    if (fake_ns) {
        return *fake_ns;
    }
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000u + (uint64_t)t.tv_nsec;
}

uint32_t board_now_us(void)
{
    return (uint32_t)(board_host_now_ns() / 1000u);
}

void board_delay_us(uint32_t us)
{
    if (fake_ns) {
        *fake_ns += (uint64_t)us * 1000u;
        return;
    }
    struct timespec t = {.tv_sec = us / 1000000u, .tv_nsec = (long)(us % 1000000u) * 1000};
    while (nanosleep(&t, &t) != 0) {
    }
}

void board_spi_begin(void)
{
    dwm_select(1);
}

void board_spi_xfer(const uint8_t *tx, uint8_t *rx, size_t n)
{
    dwm_xfer(tx, rx, n);
}

void board_spi_end(void)
{
    dwm_select(0);
}

void board_dw_reset(void)
{
    dwm_reset();
    board_delay_us(5000); /* RSTn released: the chip is in INIT after about 5 ms (user manual 2.4) */
}

int board_dw_irq(void)
{
    return dwm_irq();
}

void board_air_expect(const struct radio_expect *expect)
{
    dwm_expect(expect);
}
