"""Slot table and superframe clock: collision-free, refused when too long, no cumulative drift."""

from __future__ import annotations

import asyncio
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pcc.errors import UserError
from pcc.gateway.acquisition.node_session import Backoff
from pcc.gateway.acquisition.settings import MeshConfig, load_mesh_config
from pcc.gateway.acquisition.tdma import SlotTableError, SuperframeClock, compute_slot_table

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone


def test_default_table_one_slot_per_transmitter_in_the_period():
    cfg = MeshConfig()
    table = compute_slot_table(cfg)
    assert [s.node_id for s in table.slots] == [0, 1, 2, 3]
    assert table.collisions() == []
    assert table.used_s <= table.period_s
    assert table.slots[0].offset_s >= cfg.sync_margin_s + cfg.guard_s
    assert table.slot_of(4) is None  # receivers never transmit


@settings(max_examples=200, deadline=None)
@given(
    rate_hz=st.floats(5, 200),
    slot_s=st.floats(0.0003, 0.01),
    guard_s=st.floats(0, 0.002),
    margin_s=st.floats(0, 0.003),
)
def test_any_table_is_collision_free_or_refused(rate_hz, slot_s, guard_s, margin_s):
    kwargs = dict(superframe_rate_hz=rate_hz, slot_length_s=slot_s, guard_s=guard_s, sync_margin_s=margin_s,
                  timing={"epoch_deadline_s": 0.01})  # fmt: skip
    fits = margin_s + 4 * (guard_s + slot_s) + guard_s <= 1.0 / rate_hz + 1e-12
    try:
        cfg = load_mesh_config(**kwargs)
    except UserError as exc:
        assert not fits or "ring_capacity" in str(exc)
        return
    assert fits
    table = compute_slot_table(cfg)
    assert table.collisions() == []
    assert all(s.end_s + guard_s <= table.period_s + 1e-12 for s in table.slots)


def test_refusal_names_the_figures():
    cfg = MeshConfig()
    too_long = cfg.model_copy(update={"slot_length_s": 0.01})
    with pytest.raises(SlotTableError, match="slot_length_s") as info:
        compute_slot_table(too_long)
    assert "period 25.000 ms" in str(info.value)


def test_clock_deadlines_are_absolute():
    clock = SuperframeClock(0.025, origin_monotonic=100.0)
    ticks = [clock.next_tick(100.0 + k * 0.025 + 0.003) for k in range(1000)]  # each woken 3 ms late
    assert [t.seq for t in ticks] == list(range(1000))
    assert ticks[-1].deadline_monotonic == pytest.approx(100.0 + 999 * 0.025)
    assert ticks[-1].t_unix - ticks[0].t_unix == pytest.approx(999 * 0.025)


def test_clock_skips_superframes_missed_by_a_stall():
    clock = SuperframeClock(0.025, origin_monotonic=0.0)
    assert clock.next_tick(0.0).seq == 0
    t = clock.next_tick(0.1101)  # stalled: superframes 1..3 are over
    assert (t.seq, t.skipped) == (4, 3)
    assert t.deadline_monotonic == pytest.approx(0.1)
    assert clock.next_tick(0.111).seq == 5
    assert clock.skipped_total == 3


def test_clock_keeps_the_rate_on_the_event_loop():
    async def run():
        clock = SuperframeClock(0.025)
        t0 = time.monotonic()
        tick = await clock.wait()
        while tick.seq < 39:  # a loaded host may skip one; the deadlines do not move
            tick = await clock.wait()
        return tick, t0, time.monotonic() - t0, clock

    tick, t0, elapsed, clock = asyncio.run(run())
    assert tick.seq == 39
    assert tick.deadline_monotonic - clock.origin_monotonic == pytest.approx(39 * 0.025)
    assert 39 * 0.025 - 0.002 <= elapsed <= 39 * 0.025 + 0.05


def test_backoff_doubles_and_resets():
    b = Backoff(0.1, 1.0)
    assert [b.next_delay_s() for _ in range(6)] == [0.1, 0.2, 0.4, 0.8, 1.0, 1.0]
    b.reset()
    assert b.next_delay_s() == 0.1
