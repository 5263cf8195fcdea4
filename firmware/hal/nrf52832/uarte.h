/* UARTE0 at 921,600 baud with EasyDMA both ways (PROTOCOL.md 6: the busiest node needs 70 % of it). */
#ifndef NRF_UARTE_H
#define NRF_UARTE_H

#include <stdint.h>

void uarte_init(void);
/* Bytes received since the last call (at most the ring; older ones are lost): *data points into
 * the ring, and the call returns the contiguous part; call again for the rest. */
uint16_t uarte_rx(const uint8_t **data);
/* Whether the DMA is free to take the next bytes; uarte_tx starts it on them (at most 255). */
int uarte_tx_idle(uint16_t *sent);
void uarte_tx(const uint8_t *data, uint16_t len);
/* RXSTARTED: point the next reception at the other half of the ring (vector table entry). */
void UARTE0_UART0_IRQHandler(void);

#endif
