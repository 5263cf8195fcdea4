"""The batched table writer shared by the position log and the zone events."""

from __future__ import annotations

import asyncio

from pcc.gateway.service.store.write_queue import WriteQueue


def test_a_failed_batch_waits_for_the_next_try_and_the_bound_drops_the_oldest():
    written: list[list[dict]] = []
    fail = [True]

    def write(rows):
        if fail[0]:
            raise ConnectionError("database away")
        written.append(rows)

    q = WriteQueue(write, max_rows=3, what="test")
    for i in range(2):
        q.append({"i": i})
    asyncio.run(q.flush())
    assert (q.errors, len(q), q.written) == (1, 2, 0)
    for i in range(2, 4):
        q.append({"i": i})
    assert q.dropped == 1 and len(q) == 3
    q.discard(lambda row: row["i"] != 2)
    fail[0] = False
    asyncio.run(q.flush())
    assert written == [[{"i": 1}, {"i": 3}]] and q.written == 2 and len(q) == 0


def test_a_flush_waits_for_the_batch_in_flight():
    """A reader's flush returns only once every row appended before it is written."""
    import threading

    written: list[dict] = []
    release = threading.Event()

    def write(rows):
        if rows[0]["i"] == 0:
            release.wait(5)  # the background batch is slow
        written.extend(rows)

    async def main():
        q = WriteQueue(write, max_rows=100, what="test")
        q.append({"i": 0})
        background = asyncio.create_task(q.flush())
        await asyncio.sleep(0.05)
        q.append({"i": 1})
        reader = asyncio.create_task(q.flush())
        await asyncio.sleep(0.05)
        assert not reader.done()
        release.set()
        await reader
        assert [r["i"] for r in written] == [0, 1]
        await background

    asyncio.run(main())
