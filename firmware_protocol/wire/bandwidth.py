"""The bandwidth table of PROTOCOL.md, computed from the codec's own frame sizes.

`python -m pcc.firmware_protocol.wire.bandwidth` prints the Markdown table; a test checks that
PROTOCOL.md carries the same numbers, so the spec cannot drift from the code.
"""

from __future__ import annotations

from dataclasses import dataclass

from pcc.constants import LINKS, SUPERFRAME_RATE_HZ, WINDOW_TAPS
from pcc.firmware_protocol.wire.codec import FRAME_OVERHEAD_BYTES, PAYLOAD_BYTES, cir_report_frame_bytes
from pcc.firmware_protocol.wire.messages import MsgType

STANDARD_BAUDS = (115_200, 230_400, 460_800, 921_600, 1_000_000, 1_500_000, 2_000_000, 3_000_000, 4_000_000)
UART_BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop
MARGIN = 1.3  # the link may be at most 1/1.3 = 77 % busy


@dataclass(frozen=True)
class NodeLoad:
    node: str
    reports_per_superframe: int
    up_bytes_per_superframe: int  # node -> gateway
    up_bytes_per_s: float
    down_bytes_per_s: float  # gateway -> node (SYNC)
    min_baud: int  # slowest standard UART rate with MARGIN; 0 if none suffices


def reports_per_node(links=LINKS) -> dict[int, int]:
    out = {i: 0 for i in range(6)}
    for link in links:
        out[int(link.split("-")[1])] += 1
    return out


def loads(rate_hz: float = SUPERFRAME_RATE_HZ, n_taps: int = WINDOW_TAPS, heartbeat_hz: float = 2.0) -> list[NodeLoad]:
    report = cir_report_frame_bytes(n_taps)
    status = FRAME_OVERHEAD_BYTES + PAYLOAD_BYTES[MsgType.STATUS]
    sync = FRAME_OVERHEAD_BYTES + PAYLOAD_BYTES[MsgType.SYNC]
    rows = []
    per_node = reports_per_node()
    for node, k in per_node.items():
        up_sf = k * report
        up_s = up_sf * rate_hz + status * heartbeat_hz
        rows.append(NodeLoad(str(node), k, up_sf, up_s, sync * rate_hz, _min_baud(up_s)))
    up_sf = sum(r.up_bytes_per_superframe for r in rows)
    up_s = sum(r.up_bytes_per_s for r in rows)
    rows.append(NodeLoad("all (one shared link)", sum(per_node.values()), up_sf, up_s,
                         sync * rate_hz * len(per_node), _min_baud(up_s)))
    return rows


def _min_baud(bytes_per_s: float) -> int:
    need = bytes_per_s * UART_BITS_PER_BYTE * MARGIN
    return next((b for b in STANDARD_BAUDS if b >= need), 0)


def markdown_table(rate_hz: float = SUPERFRAME_RATE_HZ, n_taps: int = WINDOW_TAPS) -> str:
    lines = [
        "| node | reports / superframe | node->gateway bytes / superframe | node->gateway bytes / s | "
        "gateway->node bytes / s | slowest UART baud (8N1, 30 % margin) | load at that baud |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in loads(rate_hz, n_taps):
        busy = f"{100 * r.up_bytes_per_s * UART_BITS_PER_BYTE / r.min_baud:.0f} %" if r.min_baud else "-"
        baud = f"{r.min_baud:,}" if r.min_baud else "-"
        lines.append(f"| {r.node} | {r.reports_per_superframe} | {r.up_bytes_per_superframe:,} | "
                     f"{r.up_bytes_per_s:,.0f} | {r.down_bytes_per_s:,.0f} | {baud} | {busy} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table())
