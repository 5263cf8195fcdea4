/* The host board: time from CLOCK_MONOTONIC (or a clock a test drives), SPI into the model. */
#ifndef HOST_BOARD_HOST_H
#define HOST_BOARD_HOST_H

#include <stdint.h>

/* Nanoseconds on the board's clock (the model's time too). */
uint64_t board_host_now_ns(void);
/* A test's clock instead of CLOCK_MONOTONIC: board_delay_us then advances it. */
void board_host_fake_clock(uint64_t *ns);

#endif
