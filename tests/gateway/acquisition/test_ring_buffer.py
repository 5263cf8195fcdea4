"""Ring buffer: assembly by sequence number, deadlines, late/duplicate counting, missing-link policy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pcc.gateway.acquisition.ring_buffer import AGE_NEVER, RingBuffer, epochs_from_recording, seq_diff
from pcc.gateway.acquisition.window import align_window, iq_to_complex

L = 14


def window(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.normal(size=90) + 1j * rng.normal(size=90)).astype(np.complex64)


def fill(ring: RingBuffer, seq: int, links=range(L), t_mono=0.0):
    done = False
    for link in links:
        done = ring.add(seq, link, window(seq * 100 + link), {"rxpacc": 1000 + link}, t_mono + link * 1e-4)
    return done


def test_complete_superframe_is_released_at_once():
    ring = RingBuffer(L)
    ring.open(7, 1000.0, deadline_monotonic=10.0)
    assert fill(ring, 7, t_mono=5.0)
    (ep,) = ring.poll(5.1)
    assert ep.seq == 7 and ep.t == 1000.0 and ep.complete and not ep.degraded
    assert ep.cir.shape == (L, 90) and ep.cir.dtype == np.complex64
    np.testing.assert_array_equal(ep.cir[3], window(703))
    assert ep.diag["rxpacc"][13] == 1013
    assert ep.t_last_report_monotonic == pytest.approx(5.0 + 13e-4)
    assert (ep.age_frames == 0).all()


def test_incomplete_waits_for_its_deadline_and_then_flags_never_seen_links():
    ring = RingBuffer(L)
    ring.open(0, 0.0, deadline_monotonic=1.0)
    assert not fill(ring, 0, links=range(L - 1))
    assert ring.poll(0.99) == []
    (ep,) = ring.poll(1.0)
    assert not ep.complete and ep.degraded  # link 13 never reported: zeros
    assert not ep.link_mask[13] and ep.age_frames[13] == AGE_NEVER
    assert not ep.cir[13].any()
    assert ring.link_missing[13] == 1


def test_hold_last_value_then_degrade():
    ring = RingBuffer(L, hold_frames=2)
    out = []
    for seq in range(5):
        ring.open(seq, seq * 0.025, deadline_monotonic=seq + 0.5)
        fill(ring, seq, links=range(L) if seq == 0 else range(1, L))  # link 0 lost after seq 0
        out += ring.poll(seq + 0.5)
    assert [e.degraded for e in out] == [False, False, False, True, True]
    assert [int(e.age_frames[0]) for e in out] == [0, 1, 2, 3, 4]
    for e in out[1:3]:
        np.testing.assert_array_equal(e.cir[0], window(0))  # held
        assert e.diag["rxpacc"][0] == 0  # diagnostics are not held
    assert not out[3].cir[0].any()
    # link 0 returns: fresh again at once
    ring.open(5, 0.125, 5.5)
    fill(ring, 5)
    (e,) = ring.poll(5.0)
    assert e.complete and not e.degraded


def test_late_duplicate_and_unexpected_are_counted_and_dropped():
    ring = RingBuffer(L)
    ring.open(1, 0.0, 1.0)
    fill(ring, 1)
    ring.poll(0.0)
    ring.open(2, 0.0, 2.0)
    assert not ring.add(1, 0, window(0), None, 0.0)  # superframe 1 already released
    ring.add(2, 0, window(1), None, 0.0)
    ring.add(2, 0, window(2), None, 0.0)  # duplicate: the first one is kept
    ring.add(9, 0, window(3), None, 0.0)  # never opened
    ring.add(2, 99, window(3), None, 0.0)  # no such link
    assert (ring.stats.late, ring.stats.duplicate, ring.stats.unexpected) == (1, 1, 2)
    assert ring.link_late[0] == 1 and ring.link_duplicate[0] == 1
    (ep,) = ring.flush()
    np.testing.assert_array_equal(ep.cir[0], window(1))


def test_releases_in_order_and_bounded_memory():
    ring = RingBuffer(L, capacity=4)
    for seq in range(3):
        ring.open(seq, 0.0, 100.0 + seq)
    fill(ring, 1)  # 1 complete, 0 not: 1 waits for 0
    assert ring.poll(50.0) == []
    assert [e.seq for e in ring.poll(100.0)] == [0, 1]
    for seq in range(3, 10):  # more open than capacity: the oldest are forced out
        forced = ring.open(seq, 0.0, 1000.0)
        assert all(e.seq < seq for e in forced)
    assert ring.pending <= 4 and ring.stats.overflow > 0
    with pytest.raises(ValueError, match="must increase"):
        ring.open(5, 0.0, 0.0)


def test_sequence_wraps_at_32_bits():
    ring = RingBuffer(L)
    seqs = [2**32 - 2, 2**32 - 1, 0, 1]
    got = []
    for s in seqs:
        ring.open(s, 0.0, 0.0)
        fill(ring, s)
        got += [e.seq for e in ring.poll(0.0)]
    assert got == seqs
    assert seq_diff(0, 2**32 - 1) == 1
    ring.add(2**32 - 1, 0, window(0), None, 0.0)
    assert ring.stats.late == 1


def test_replay_reproduces_live_epochs():
    rng = np.random.default_rng(1)
    live = RingBuffer(L, hold_frames=3)
    epochs = []
    for seq in range(60):
        live.open(seq, seq * 0.025, seq + 0.5)
        links = [k for k in range(L) if rng.random() > 0.2]
        fill(live, seq, links=links)
        epochs += live.poll(seq + 0.5)
    cir = np.stack([e.cir for e in epochs])
    mask = np.stack([e.link_mask for e in epochs])
    replayed = list(
        epochs_from_recording(cir, np.array([e.t for e in epochs]), link_mask=mask, hold_frames=3,
                              seq=np.array([e.seq for e in epochs]))
    )  # fmt: skip
    assert len(replayed) == len(epochs)
    for a, b in zip(epochs, replayed, strict=True):
        np.testing.assert_array_equal(a.cir, b.cir)
        assert a.degraded == b.degraded and a.seq == b.seq
        np.testing.assert_array_equal(a.age_frames, b.age_frames)


def test_align_window_shifts_to_the_first_path():
    taps = np.arange(90).astype(np.complex64)
    # first path at absolute tap 750, window cut at 745: index 5 already -> no shift
    np.testing.assert_array_equal(align_window(taps, 750 * 64 + 17, 745, 5), taps)
    # window cut 2 taps early: the first path sits at index 7, shifted to 5; tail zero-filled
    out = align_window(taps, 750 * 64, 743, 5)
    np.testing.assert_array_equal(out[:88], taps[2:])
    assert not out[88:].any()
    out = align_window(taps, 750 * 64, 747, 5)  # cut late: shifted right, head zero-filled
    np.testing.assert_array_equal(out[2:], taps[:88])
    assert not out[:2].any()


def test_iq_to_complex():
    iq = np.array([1, -2, 3, 4], dtype=np.int16)
    np.testing.assert_array_equal(iq_to_complex(iq), np.array([1 - 2j, 3 + 4j], dtype=np.complex64))


def test_lost_report_releases_when_its_receiver_moves_on():
    link_rx = [1, 2, 3, 2, 3, 3, 4, 5, 4, 5, 4, 5, 4, 5]  # the default links' receivers
    ring = RingBuffer(L, link_rx=link_rx)
    ring.open(0, 0.0, deadline_monotonic=100.0)
    fill(ring, 0)
    assert [e.seq for e in ring.poll(0.0)] == [0]
    ring.open(1, 0.025, deadline_monotonic=100.0)
    ring.open(2, 0.05, deadline_monotonic=100.0)
    fill(ring, 1, links=[k for k in range(L) if k != 6])  # 0-4 lost on air
    assert ring.poll(0.0) == []  # node 4 may still send it
    ring.add(2, 8, window(1), None, 0.0)  # node 4 reports superframe 2: 0-4 of superframe 1 is gone
    (ep,) = ring.poll(0.0)
    assert ep.seq == 1 and not ep.link_mask[6] and ep.usable_mask[6] and not ep.degraded
    fill(ring, 2)
    assert [e.seq for e in ring.poll(0.0)] == [2]
    ring.open(3, 0.075, deadline_monotonic=100.0)
    fill(ring, 3, links=[k for k in range(L) if link_rx[k] != 5])
    assert ring.poll(0.0) == []
    ring.set_receiver_down(5, True)  # node 5 is lost: stop waiting for it
    (ep,) = ring.poll(0.0)
    assert ep.seq == 3 and ep.link_mask.sum() == L - 4


def test_final_report_settles_its_receivers_missing_links_at_once():
    link_rx = [1, 2, 3, 2, 3, 3, 4, 5, 4, 5, 4, 5, 4, 5]
    node4 = [k for k in range(L) if link_rx[k] == 4]  # links 6, 8, 10, 12
    ring = RingBuffer(L, link_rx=link_rx)
    ring.open(1, 0.0, deadline_monotonic=100.0)
    fill(ring, 1, links=[k for k in range(L) if k not in node4])
    ring.add(1, 6, window(1), None, 0.01)
    ring.add(1, 8, window(2), None, 0.02)
    ring.add(1, 12, window(3), None, 0.03)  # 2-4 (link 10) lost on air; not FINAL
    assert ring.poll(0.03) == []  # without FINAL: node 4 may still send it (the 1.0 rule)
    ring.add(1, 12, window(3), None, 0.04, final=True)  # a second copy, now FINAL: still a duplicate
    (ep,) = ring.poll(0.04)
    assert ep.seq == 1 and not ep.link_mask[10] and ep.link_mask.sum() == L - 1
    assert ep.t_last_report_monotonic == 0.03 and ring.stats.duplicate == 1

    # FINAL on the last link sent, one link missing: released by that report, before any deadline
    ring.open(2, 0.025, deadline_monotonic=100.0)
    fill(ring, 2, links=[k for k in range(L) if k != 6])
    assert ring.poll(0.05) == []
    ring.open(3, 0.05, deadline_monotonic=100.0)
    ring.add(3, 6, window(4), None, 0.05)  # node 4 moved on: the 1.0 rule releases 2
    assert [e.seq for e in ring.poll(0.05)] == [2]

    # FINAL from one receiver settles only that receiver's links
    fill(ring, 3, links=[k for k in range(L) if link_rx[k] not in (4, 5)])
    ring.add(3, 8, window(5), None, 0.06, final=True)
    assert ring.poll(0.06) == []  # node 5 has sent nothing yet
    ring.add(3, 7, window(6), None, 0.07, final=True)
    (ep,) = ring.poll(0.07)
    assert ep.seq == 3 and ep.link_mask.sum() == L - 5

    # an LDEERR report (no window) can still carry FINAL; a report after it is late
    ring.open(4, 0.075, deadline_monotonic=100.0)
    fill(ring, 4, links=[k for k in range(L) if k != 13])
    ring.mark_final(4, 5)
    assert [e.seq for e in ring.poll(0.08)] == [4]
    ring.add(4, 13, window(7), None, 0.09)
    assert ring.stats.late == 1 and ring.link_late[13] == 1
    ring.mark_final(99, 5)  # a superframe never opened: ignored
    assert ring.pending == 0


@settings(max_examples=150, deadline=None)
@given(
    events=st.lists(
        st.tuples(st.integers(0, 30), st.integers(0, L), st.booleans(), st.booleans()),  # (seq, link or "open next", poll?, FINAL?)
        max_size=300,
    ),
    hold=st.integers(0, 4),
)
def test_any_arrival_order_is_accounted_for(events, hold):
    """Whatever arrives (late, early, twice, for no link), every opened superframe is released once,
    in order, and every report is either stored or counted."""
    ring = RingBuffer(L, capacity=6, hold_frames=hold, link_rx=[1, 2, 3, 2, 3, 3, 4, 5, 4, 5, 4, 5, 4, 5])
    opened, released, now = 0, [], 0.0
    for seq, link, do_poll, final in events:
        now += 0.01
        if link == L:  # open the next superframe
            released += [e.seq for e in ring.open(opened, now, now + 0.06)]
            opened += 1
            continue
        ring.add(seq, link, window(seq), None, now, final=final)
        if do_poll:
            released += [e.seq for e in ring.poll(now)]
    released += [e.seq for e in ring.flush(now)]
    assert released == list(range(opened))
    st_ = ring.stats
    n_adds = sum(1 for _, link, _, _ in events if link != L)
    assert st_.reports + st_.late + st_.duplicate + st_.unexpected == n_adds
    assert st_.emitted == opened and ring.pending == 0


def test_add_superframe_leaves_the_same_state_as_one_add_per_link():
    rng = np.random.default_rng(7)
    n = 60
    cir = (rng.normal(size=(n, L, 90)) + 1j * rng.normal(size=(n, L, 90))).astype(np.complex64)
    mask = rng.random((n, L)) > 0.2
    mask[10:16, 3] = False  # a link gone for longer than the hold
    mask[20] = False  # a superframe nobody reported
    rxpacc = rng.integers(800, 1200, (n, L)).astype(np.uint16)
    link_rx = [4 if i % 2 else 5 for i in range(L)]
    one, many = (RingBuffer(L, hold_frames=3, link_rx=link_rx) for _ in range(2))
    for i in range(n):
        for ring in (one, many):
            ring.open(i, float(i), float("inf"))
        done = one.add_superframe(i, cir[i], mask[i], {"rxpacc": rxpacc[i]}, 0.5 + i)
        done_many = False
        for link in np.flatnonzero(mask[i]):
            done_many = many.add(i, int(link), cir[i, link], {"rxpacc": int(rxpacc[i, link])}, 0.5 + i)
        assert done == done_many
        (a,), (b,) = one.flush(1.0 + i), many.flush(1.0 + i)
        for name in ("seq", "t", "degraded", "t_last_report_monotonic", "t_emit_monotonic"):
            assert getattr(a, name) == getattr(b, name)
        for name in ("cir", "link_mask", "usable_mask", "age_frames"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        for name in b.diag:
            np.testing.assert_array_equal(a.diag[name], b.diag[name])
    assert one.stats == many.stats and one._rx_latest == many._rx_latest
    np.testing.assert_array_equal(one.link_reports, many.link_reports)
    one.open(n, 0.0, float("inf"))
    one.add(n, 0, cir[0, 0], None, 0.0)
    with pytest.raises(ValueError, match="open and empty"):
        one.add_superframe(n, cir[0], mask[0], None, 0.0)


def test_diagnostics_as_a_record_are_stored_as_the_same_fields_by_name():
    """The live acquisition hands a report's diagnostics over as one tuple in DIAG_FIELDS order;
    the epoch carries the same values as from a name -> value mapping."""
    from pcc.gateway.contract import DIAG_FIELDS

    values = {name: 100 + i for i, name in enumerate(DIAG_FIELDS)}
    values["window_start_tap"], values["rx_timestamp"] = -3, 2**39 + 5  # a signed field, a 40-bit one
    by_name, as_record = RingBuffer(L), RingBuffer(L)
    for ring, diag in ((by_name, values), (as_record, tuple(values[n] for n in DIAG_FIELDS))):
        ring.open(1, 0.0, float("inf"))
        for link in range(L):
            ring.add(1, link, window(link), diag, 0.0)
    (a,), (b,) = by_name.poll(0.0), as_record.poll(0.0)
    for name in DIAG_FIELDS:
        np.testing.assert_array_equal(a.diag[name], b.diag[name])
        assert int(b.diag[name][0]) == values[name]
