/* What a board gives the node: a microsecond clock, a delay, the DW1000's SPI, reset and IRQ
 * lines. hal/nrf52832/ implements it for the DWM1001, hal/host/ over the register-level model. */
#ifndef NODE_BOARD_H
#define NODE_BOARD_H

#include <stddef.h>
#include <stdint.h>

/* Free-running microseconds (wraps after 71 minutes; users compare differences). */
uint32_t board_now_us(void);
void board_delay_us(uint32_t us);

/* One SPI transaction to the DW1000: chip select low from begin to end; xfer shifts n bytes out
 * of `tx` (zeros when NULL) while shifting n bytes into `rx` (dropped when NULL). */
void board_spi_begin(void);
void board_spi_xfer(const uint8_t *tx, uint8_t *rx, size_t n);
void board_spi_end(void);
/* Pulse the DW1000's RSTn and wait until it may be spoken to. */
void board_dw_reset(void);
/* Whether the DW1000 raised its IRQ line since the last call. */
int board_dw_irq(void);

#endif
