/* The DWM1001 node: clocks, pins, then the node's main loop (it never sleeps: the board is on USB
 * power, and polling keeps the SYNC-to-slot latency at a few microseconds). */
#include "board.h"
#include "dwm1001.h"
#include "node.h"
#include "nrf52832.h"
#include "uarte.h"

static struct node node;

static uint8_t node_id(void)
{
    uint32_t v = UICR_CUSTOMER(0);
    return v == UICR_ERASED ? DEFAULT_NODE_ID : (uint8_t)v;
}

static uint8_t node_role(uint8_t id)
{
    uint32_t v = UICR_CUSTOMER(1);
    if (v == UICR_ERASED) {
        return id >= FIRST_RECEIVER_ONLY_ID ? PCC_ROLE_RECEIVER : PCC_ROLE_TRANSCEIVER;
    }
    return v ? PCC_ROLE_RECEIVER : PCC_ROLE_TRANSCEIVER;
}

int main(void)
{
    board_clock_init();
    P0_OUTSET = (1u << PIN_LED_GREEN) | (1u << PIN_LED_RED); /* LEDs off (active low) */
    P0_PIN_CNF(PIN_LED_GREEN) = PIN_CNF_OUTPUT;
    P0_PIN_CNF(PIN_LED_RED) = PIN_CNF_OUTPUT;
    board_spi_init(0);
    uarte_init();
    uint8_t id = node_id();
    node_init(&node, id, node_role(id), board_now_us());
    board_spi_init(1); /* the PLL is locked once the chip is configured for the LDE load */
    P0_OUTCLR = 1u << (node.device_id == PCC_DW1000_DEVICE_ID ? PIN_LED_GREEN : PIN_LED_RED);
    for (;;) {
        const uint8_t *in;
        uint16_t n;
        while ((n = uarte_rx(&in)) != 0) {
            node_rx(&node, in, n, board_now_us());
        }
        node_poll(&node, board_now_us());
        uint16_t sent;
        if (uarte_tx_idle(&sent)) {
            if (sent) {
                node_tx_done(&node, sent);
            }
            const uint8_t *out;
            uint16_t len = node_tx_peek(&node, &out);
            if (len) {
                uarte_tx(out, len);
            }
        }
    }
}
