"""TDMA: who transmits when, and the gateway's superframe clock.

The slot table is computed once from the configuration and refused if it does not fit the period;
the clock hands out superframe deadlines on absolute multiples of the period from one monotonic
origin, so a late wake-up never shifts the ones after it (no cumulative drift), and a stall longer
than a period skips the missed sequence numbers instead of bunching them up.

Pure timing: nothing here knows the protocol or the serial links, and the mesh settings reach it
only through the `SlotPlan` protocol (so `pcc.gateway.acquisition.settings` can validate a table
without an import cycle).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol


class SlotPlan(Protocol):
    """What the slot table is computed from (a `pcc.gateway.acquisition.settings.MeshConfig`)."""

    superframe_rate_hz: float
    sync_margin_s: float
    guard_s: float
    slot_length_s: float

    @property
    def transmitters(self) -> Sequence[int]: ...


class SlotTableError(ValueError):
    """The transmit slots (with their guard times) do not fit the superframe."""


@dataclass(frozen=True)
class Slot:
    node_id: int
    offset_s: float  # from the superframe start (the SYNC)
    length_s: float

    @property
    def end_s(self) -> float:
        return self.offset_s + self.length_s


@dataclass(frozen=True)
class SlotTable:
    period_s: float
    guard_s: float
    slots: tuple[Slot, ...]

    @property
    def used_s(self) -> float:
        return (self.slots[-1].end_s + self.guard_s) if self.slots else 0.0

    def slot_of(self, node_id: int) -> Slot | None:
        for s in self.slots:
            if s.node_id == node_id:
                return s
        return None

    def collisions(self) -> list[tuple[int, int]]:
        """Pairs of nodes whose slots (widened by the guard time) overlap; empty for a valid table."""
        out = []
        ordered = sorted(self.slots, key=lambda s: s.offset_s)
        for a, b in zip(ordered, ordered[1:], strict=False):
            if a.end_s + self.guard_s > b.offset_s + 1e-12:
                out.append((a.node_id, b.node_id))
        return out


def compute_slot_table(config: SlotPlan) -> SlotTable:
    """One slot per transmitter, after `sync_margin_s`, each preceded by `guard_s`, plus a final guard.

    Raises SlotTableError naming the figures when the table is longer than the period.
    """
    period_s = 1.0 / config.superframe_rate_hz
    slots = []
    t = config.sync_margin_s
    for node_id in config.transmitters:
        t += config.guard_s
        slots.append(Slot(node_id=node_id, offset_s=t, length_s=config.slot_length_s))
        t += config.slot_length_s
    table = SlotTable(period_s=period_s, guard_s=config.guard_s, slots=tuple(slots))
    if table.used_s > period_s + 1e-12:
        n = len(slots)
        raise SlotTableError(
            f"slot table does not fit the superframe: sync_margin_s {config.sync_margin_s * 1e3:.3f} ms + "
            f"{n} x (guard_s {config.guard_s * 1e3:.3f} ms + slot_length_s {config.slot_length_s * 1e3:.3f} ms) + "
            f"guard = {table.used_s * 1e3:.3f} ms > period {period_s * 1e3:.3f} ms "
            f"(superframe_rate_hz {config.superframe_rate_hz:g}); shorten the slots or lower the rate"
        )
    return table


@dataclass(frozen=True)
class Tick:
    seq: int  # superframe sequence number (32-bit on the wire)
    deadline_monotonic: float  # when this superframe starts, on the monotonic clock
    t_unix: float  # the same instant in Unix seconds
    skipped: int  # superframes skipped just before this one because the loop woke too late


class SuperframeClock:
    """Absolute superframe deadlines: superframe k starts at origin + k * period.

    `t_unix` maps the same instants to wall-clock time with one offset measured at the origin, so
    superframe times are evenly spaced even if NTP steps the system clock meanwhile.
    """

    def __init__(self, period_s: float, *, start_seq: int = 0, origin_monotonic: float | None = None) -> None:
        self.period_s = period_s
        self.origin_monotonic = time.monotonic() if origin_monotonic is None else origin_monotonic
        self.origin_unix = time.time() - (time.monotonic() - self.origin_monotonic)
        self.start_seq = start_seq
        self._k = 0
        self.skipped_total = 0
        self.late_wakeups = 0

    def deadline(self, k: int) -> float:
        return self.origin_monotonic + k * self.period_s

    def next_tick(self, now_monotonic: float) -> Tick:
        """The next superframe not yet in the past by more than one period."""
        k = self._k
        skipped = 0
        # A deadline missed by a whole period is dropped: its slots are over.
        behind = int((now_monotonic - self.deadline(k)) // self.period_s)
        if behind >= 1:
            skipped = behind
            k += behind
        self._k = k + 1
        self.skipped_total += skipped
        return Tick(
            seq=(self.start_seq + k) & 0xFFFFFFFF,
            deadline_monotonic=self.deadline(k),
            t_unix=self.origin_unix + k * self.period_s,
            skipped=skipped,
        )

    async def wait(self) -> Tick:
        """Sleep until the next deadline and return its tick."""
        tick = self.next_tick(time.monotonic())
        delay = tick.deadline_monotonic - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        else:
            self.late_wakeups += 1
        return tick
