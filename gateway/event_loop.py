"""Which asyncio event loop the gateway's two threads run on: uvloop's where it is installed, else
asyncio's own.

Why: the gateway wakes about a dozen times a superframe on its two loops (the acquisition's thread:
six links' reads, the SYNC clock, the epoch deadline; the service's: one hand-off a superframe,
then a send to every WebSocket client, MQTT, the position log). In asyncio's own loop each wake-up
runs `_run_once`, the selector's wrappers and a Handle per callback in Python, and its socket
transports write in Python; uvloop (libuv, installed with uvicorn[standard], which picks it for a
server it runs itself) does all of that in C. Measured side by side (bench/compare_serve_settings.py,
docs/performance.md).

What differs for the code on it: uvloop's timers keep milliseconds, so a `call_at` may run up to
about a millisecond before its time on the monotonic clock (`runner.py` re-arms the epoch
deadline's timer when it is early). The SYNC clock sleeps to each deadline as before; measured,
its SYNCs leave closer to it on uvloop (p50 0.4-0.5 ms late against 1.0-1.1 ms: asyncio's loop
rounds an epoll timeout up to the next millisecond).

`event_loop = "asyncio"` (`PCC_EVENT_LOOP`) keeps asyncio's own loop; "auto" (the default) falls
back to it where uvloop is not installed (it is not on Windows).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Literal

from pcc.errors import UserError

EventLoopChoice = Literal["auto", "uvloop", "asyncio"]
LoopFactory = Callable[[], asyncio.AbstractEventLoop]


def loop_factory(choice: EventLoopChoice = "auto") -> LoopFactory:
    """The factory of new event loops for `choice`; UserError for "uvloop" where it is not installed."""
    if choice == "asyncio":
        return asyncio.new_event_loop
    try:
        import uvloop
    except ImportError:
        if choice == "uvloop":
            raise UserError("event_loop = \"uvloop\" but uvloop is not installed: pip install uvloop, "
                            "or event_loop = \"asyncio\"") from None
        return asyncio.new_event_loop
    return uvloop.new_event_loop


def loop_name(loop: asyncio.AbstractEventLoop) -> str:
    """"uvloop" or "asyncio": what a loop is (for `pcc serve`'s start-up line)."""
    return "uvloop" if type(loop).__module__.split(".")[0] == "uvloop" else "asyncio"
