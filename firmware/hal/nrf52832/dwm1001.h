/* DWM1001 module pins (DWM1001 datasheet, pin assignment; the DWM1001-DEV schematic for the
 * UART that the on-board J-Link presents as its virtual COM port). */
#ifndef DWM1001_H
#define DWM1001_H

#define PIN_DW_SCK 16u
#define PIN_DW_MOSI 20u
#define PIN_DW_MISO 18u
#define PIN_DW_CS 17u
#define PIN_DW_IRQ 19u
#define PIN_DW_RST 24u
#define PIN_UART_TX 5u
#define PIN_UART_RX 11u
#define PIN_LED_GREEN 30u /* D9 on the DWM1001-DEV, active low */
#define PIN_LED_RED 22u   /* D11, active low */

/* Without a node id in UICR.CUSTOMER[0] (firmware/README.md) the board is node 0. */
#define DEFAULT_NODE_ID 0u
/* The default mesh (gateway/acquisition/mesh.default.toml): nodes 0-3 transmit, 4 and 5 only listen */
#define FIRST_RECEIVER_ONLY_ID 4u

/* board_dwm1001.c, besides node/board.h: the crystal and TIMER1, then SPIM1 (slow until the
 * DW1000's PLL locks) */
void board_clock_init(void);
void board_spi_init(int fast);

#endif
