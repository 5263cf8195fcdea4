"""The gateway's event loops (`pcc.gateway.event_loop`; uvloop is a dependency on Linux): uvloop's by default, asyncio's on request,
and the acquisition's epoch deadline kept on a loop whose timers keep milliseconds."""

from __future__ import annotations

import asyncio
import sys
import time

import pytest

from pcc.errors import UserError
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config
from pcc.gateway.event_loop import loop_factory, loop_name
from pcc.gateway.service.settings import ServeSettings


def test_auto_gives_uvloop_where_installed_and_asyncio_on_request():
    auto, plain = loop_factory("auto")(), loop_factory("asyncio")()
    try:
        assert loop_name(auto) == "uvloop" and loop_name(plain) == "asyncio"
        assert isinstance(plain, asyncio.BaseEventLoop)
    finally:
        auto.close()
        plain.close()
    assert ServeSettings().event_loop == "auto"
    with pytest.raises(ValueError, match="event_loop"):
        ServeSettings(event_loop="trio")


def test_without_uvloop_auto_falls_back_and_uvloop_is_refused_with_a_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "uvloop", None)  # import uvloop raises ImportError
    assert loop_factory("auto") is asyncio.new_event_loop
    with pytest.raises(UserError, match="uvloop is not installed"):
        loop_factory("uvloop")


@pytest.mark.parametrize("choice", ["asyncio", "uvloop"])
def test_an_epoch_deadline_timer_that_runs_early_comes_back_at_the_deadline(choice):
    """uvloop's `call_at` may run a callback up to about a millisecond before its time on the
    monotonic clock. The acquisition's deadline timer then re-arms itself, so a superframe whose
    reports never come is released at its deadline, not one SYNC later."""
    loop = loop_factory(choice)()
    acq = Acquisition(load_mesh_config(), own_thread=False)
    epochs = []
    acq.add_listener(epochs.append)
    for s in acq.sessions:
        acq.ring.set_receiver_down(s.node.id, False)
    acq._loop = loop
    try:
        deadline = time.monotonic() + 0.030
        acq._deliver(acq.ring.open(7, 0.0, deadline))  # no report of it will come
        acq._poll_at(deadline)  # as an early timer would
        assert epochs == [] and acq.ring.pending
        loop.run_until_complete(asyncio.sleep(0.060))
        assert [e.seq for e in epochs] == [7] and not epochs[0].complete
        assert epochs[0].t_emit_monotonic >= deadline
    finally:
        loop.close()
