"""Collects the CIR reports of each superframe, by sequence number, into epochs.

A pure core: no I/O, no clock of its own (callers pass `now`), so a test, the live acquisition and
`pcc replay` drive the very same code. Memory is preallocated: `capacity` superframes of
(L, 90) complex64 plus diagnostics, reused round-robin; nothing grows with time.

Superframes are released in sequence order, each as soon as every link has either reported or
can no longer report, or when its deadline passes. A link can no longer report once its receiver
has sent its FINAL report of that superframe (protocol 1.1: the node knows which frames it
received, so a link it did not report was lost on air), or a report for a later superframe (a
serial link keeps order: the fallback for nodes of protocol 1.0 and for a node whose FINAL report
itself was lost on the line), or its receiver is down. So an epoch with a report lost on air is
released with its receiver's last report, and never holds up the complete epochs behind it.
A report for a superframe already released is *late*; a
second report of a link for the same superframe is a *duplicate*; a report for a superframe never
opened (a node's sequence number from the future or the distant past) is *unexpected*. All three
are counted and dropped, never waited for (CIR reports are telemetry: not retransmitted).

Missing-link policy (docs/acquisition.md): a link without a fresh report keeps its last CIR for up
to `hold_frames` superframes (the epoch is not degraded: a person moves ~1 cm in 25 ms); past that,
or if it never reported, its window is zeros and the epoch is marked degraded. `link_mask` always
says which links are fresh and `age_frames` how stale the others are, so consumers can decide.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from pcc.constants import FIRST_PATH_TAP
from pcc.constants import WINDOW_TAPS as CIR_TAPS
from pcc.firmware_protocol.wire.cir_records import record_dtype, rx_timestamps
from pcc.gateway.acquisition.window import align_window
from pcc.gateway.contract import DIAG_DTYPE, DIAG_FIELDS, DiagRecords, Epoch

SEQ_MOD = 1 << 32
AGE_NEVER = np.iinfo(np.uint16).max


def seq_diff(a: int, b: int) -> int:
    """a - b on the 32-bit sequence circle, in [-2**31, 2**31)."""
    return ((a - b + (1 << 31)) % SEQ_MOD) - (1 << 31)


@dataclass
class RingStats:
    opened: int = 0
    emitted: int = 0
    complete: int = 0
    degraded: int = 0
    reports: int = 0
    late: int = 0
    duplicate: int = 0
    unexpected: int = 0
    overflow: int = 0  # superframes forced out before their deadline because the ring was full


class RingBuffer:
    """Fixed-capacity superframe assembler.

    Parameters
    ----------
    n_links : L, the number of links (axis 1 of `cir`).
    capacity : superframes held at once; must exceed epoch deadline / period.
    hold_frames : superframes a missing link keeps its last CIR before it is zeroed.
    link_rx : the receiver of each link (lets a FINAL report or a later one settle a superframe).
    first_path_tap : where `add_payload` aligns a raw report's window (`window.align_window`).

    Two ways in: `add` takes a report already decoded and aligned (tests, the general path),
    `add_payload` the bytes of a CIR_REPORT payload as they came off the wire (the live
    acquisition: one copy into a preallocated record, nothing decoded per report); the records of
    a superframe are decoded and aligned together when it is released (`_unpack`).
    """

    def __init__(
        self, n_links: int, *, capacity: int = 16, hold_frames: int = 3, link_rx: list[int] | None = None,
        first_path_tap: int = FIRST_PATH_TAP,
    ) -> None:
        if n_links < 1 or capacity < 2:
            raise ValueError("need n_links >= 1 and capacity >= 2")
        if link_rx is not None and len(link_rx) != n_links:
            raise ValueError("link_rx needs one receiver id per link")
        self.n_links = n_links
        # receiver of each link, for "can no longer report" (None: only completeness and deadlines)
        self._link_rx = None if link_rx is None else [int(r) for r in link_rx]
        self._rx_latest: dict[int, int] = {}
        # per receiver: how many links it reports, and per slot how many of them are in (lists:
        # `_settled` runs at every FINAL report, where numpy calls on a few numbers cost more)
        self._receivers = sorted(set(self._link_rx or ()))
        rx_slot = {rx: k for k, rx in enumerate(self._receivers)}
        self._link_rx_slot = [rx_slot[rx] for rx in self._link_rx or ()]
        self._rx_need = [self._link_rx.count(rx) for rx in self._receivers] if self._link_rx else []
        self._rx_down: set[int] = set()
        self.capacity = capacity
        self.hold_frames = hold_frames
        self._cir = np.zeros((capacity, n_links, CIR_TAPS), dtype=np.complex64)
        self._mask = np.zeros((capacity, n_links), dtype=bool)
        self._diag_records = np.zeros((capacity, n_links), dtype=DIAG_DTYPE)
        self._diag = {name: self._diag_records[name] for name in DIAG_FIELDS}  # field views, to fill
        # raw CIR_REPORT payloads (add_payload), decoded when their superframe is released
        self.first_path_tap = int(first_path_tap)
        self._records = np.zeros((capacity, n_links), dtype=record_dtype(CIR_TAPS))
        self._record_bytes = self._records.view(np.uint8).reshape(capacity, n_links, -1)
        self.payload_bytes = self._record_bytes.shape[-1]
        self._raw = np.zeros((capacity, n_links), dtype=bool)
        self._seq = np.full(capacity, -1, dtype=np.int64)
        self._t = np.zeros(capacity, dtype=np.float64)
        self._deadline = np.zeros(capacity, dtype=np.float64)
        self._t_last = np.zeros(capacity, dtype=np.float64)
        self._count = np.zeros(capacity, dtype=np.int32)
        # receivers whose FINAL report of the slot's superframe has arrived
        self._final_rx: list[set[int]] = [set() for _ in range(capacity)]
        self._rx_fresh: list[list[int]] = [[0] * len(self._receivers) for _ in range(capacity)]
        # open superframes in sequence order, as ring slots
        self._open: list[int] = []
        self._last_emitted: int | None = None
        # the hold state: last fresh window per link and its age
        self._held = np.zeros((n_links, CIR_TAPS), dtype=np.complex64)
        self._held_diag = np.zeros(n_links, dtype=DIAG_DTYPE)
        self._age = np.full(n_links, AGE_NEVER, dtype=np.uint16)
        self.stats = RingStats()
        self.link_reports = np.zeros(n_links, dtype=np.int64)
        self.link_missing = np.zeros(n_links, dtype=np.int64)
        self.link_late = np.zeros(n_links, dtype=np.int64)
        self.link_duplicate = np.zeros(n_links, dtype=np.int64)

    # -- filling ---------------------------------------------------------------------------
    def open(self, seq: int, t_unix: float, deadline_monotonic: float) -> list[Epoch]:
        """Start collecting superframe `seq`; returns epochs forced out to make room (normally none)."""
        seq &= SEQ_MOD - 1
        forced: list[Epoch] = []
        if self._open:
            newest = int(self._seq[self._open[-1]])
            if seq_diff(seq, newest) <= 0:
                raise ValueError(f"superframe {seq} opened after {newest}: sequence numbers must increase")
        slot = seq % self.capacity
        while self._open and (len(self._open) >= self.capacity or slot in self._open):
            self.stats.overflow += 1
            forced.append(self._emit(self._open.pop(0)))
        self._seq[slot] = seq
        self._t[slot] = t_unix
        self._deadline[slot] = deadline_monotonic
        self._t_last[slot] = 0.0
        self._count[slot] = 0
        self._final_rx[slot].clear()
        self._rx_fresh[slot] = [0] * len(self._receivers)
        self._mask[slot] = False
        self._raw[slot] = False
        self._open.append(slot)
        self.stats.opened += 1
        return forced

    def add(
        self,
        seq: int,
        link: int,
        cir: np.ndarray,
        diag: Mapping[str, int] | tuple | None,
        t_monotonic: float,
        *,
        final: bool = False,
    ) -> bool:
        """Store one link's aligned (90,) window for superframe `seq`; True if that completed it.

        `diag`: name -> value for some of DIAG_FIELDS, or a tuple of all of them in DIAG_FIELDS
        order (one store instead of ten).

        `final`: the report carried the FINAL flag, its receiver sends nothing more for `seq`, so
        its links still missing there are lost (they settle the superframe, see `poll`)."""
        seq &= SEQ_MOD - 1
        slot = self._admit(seq, link, final)
        if slot < 0:
            return False
        self._cir[slot, link] = cir
        if type(diag) is tuple:  # every field, in DIAG_FIELDS order: one store
            self._diag_records[slot, link] = diag
        elif diag:
            for name, value in diag.items():
                arr = self._diag.get(name)
                if arr is not None:
                    arr[slot, link] = value
        return self._stored(seq, slot, link, t_monotonic)

    def add_payload(self, seq: int, link: int, view: memoryview | bytes, offset: int, t_monotonic: float, *,
                    final: bool = False) -> bool:
        """`add` for a CIR_REPORT payload of the standard window (`payload_bytes` from `offset` of
        `view`) as it came off the wire: its bytes are copied into the superframe's records, and
        decoded and aligned with the others of the superframe when it is released. The caller has
        read `seq` and the link from it (`cir_records.ROUTE`) and checked its length."""
        seq &= SEQ_MOD - 1
        slot = self._admit(seq, link, final)
        if slot < 0:
            return False
        self._record_bytes[slot, link] = view[offset : offset + self.payload_bytes]
        self._raw[slot, link] = True
        return self._stored(seq, slot, link, t_monotonic)

    def _admit(self, seq: int, link: int, final: bool) -> int:
        """The slot a report of `seq` for `link` goes to, or -1 (late, unexpected, duplicate: counted)."""
        slot = seq % self.capacity
        if final and 0 <= link < self.n_links and self._link_rx is not None:
            self.mark_final(seq, self._link_rx[link])
        if self._seq[slot] != seq or slot not in self._open:
            if self._last_emitted is not None and seq_diff(seq, self._last_emitted) <= 0:
                self.stats.late += 1
                if 0 <= link < self.n_links:
                    self.link_late[link] += 1
            else:
                self.stats.unexpected += 1
            return -1
        if not 0 <= link < self.n_links:
            self.stats.unexpected += 1
            return -1
        if self._mask[slot, link]:
            self.stats.duplicate += 1
            self.link_duplicate[link] += 1
            return -1
        return slot

    def _stored(self, seq: int, slot: int, link: int, t_monotonic: float) -> bool:
        """The bookkeeping of a stored report; True if it completed its superframe."""
        self._mask[slot, link] = True
        count = int(self._count[slot]) + 1
        self._count[slot] = count
        if t_monotonic > self._t_last[slot]:
            self._t_last[slot] = t_monotonic
        self.stats.reports += 1
        self.link_reports[link] += 1
        if self._link_rx is not None:
            rx = self._link_rx[link]
            self._rx_fresh[slot][self._link_rx_slot[link]] += 1
            latest = self._rx_latest.get(rx)
            if latest is None or seq_diff(seq, latest) > 0:
                self._rx_latest[rx] = seq
        return count == self.n_links

    def add_superframe(self, seq: int, cir: np.ndarray, mask: np.ndarray, diag: Mapping[str, np.ndarray] | None,
                       t_monotonic: float) -> bool:
        """`add` for every link of a just-opened superframe at once: what a recorded frame holds.

        The same state as one `add` per link with `mask` True (tests/gateway/acquisition compare them), in
        one vectorised step instead of fourteen Python calls, which made the ring buffer as costly
        as the `lite` network in `pcc replay`. `cir` (L, 90), `mask` (L,) True = stored, `diag`
        name -> (L,) values. True if that completed the superframe."""
        seq &= SEQ_MOD - 1
        slot = seq % self.capacity
        if self._seq[slot] != seq or slot not in self._open or self._count[slot]:
            raise ValueError(f"add_superframe needs superframe {seq} open and empty")
        mask = np.asarray(mask, dtype=bool)
        n = int(np.count_nonzero(mask))
        if n == 0:
            return False
        complete = n == self.n_links
        if complete:
            self._cir[slot] = cir
        else:
            self._cir[slot, mask] = cir[mask]
        for name, values in (diag or {}).items():
            arr = self._diag.get(name)
            if arr is not None:
                if complete:  # nearly every frame: a plain row copy, not ten masked ones
                    arr[slot] = values
                else:
                    arr[slot, mask] = np.asarray(values)[mask]
        self._mask[slot] = mask
        self._count[slot] = n
        if t_monotonic > self._t_last[slot]:
            self._t_last[slot] = t_monotonic
        self.stats.reports += n
        self.link_reports += mask
        if self._link_rx is not None:
            fresh = self._rx_fresh[slot]
            for link in np.flatnonzero(mask).tolist():
                fresh[self._link_rx_slot[link]] += 1
            for rx in {self._link_rx[link] for link in np.flatnonzero(mask)}:
                latest = self._rx_latest.get(rx)
                if latest is None or seq_diff(seq, latest) > 0:
                    self._rx_latest[rx] = seq
        return n == self.n_links

    def mark_final(self, seq: int, rx: int) -> None:
        """Receiver `rx` sent its FINAL report of superframe `seq`, even one that could not be stored
        (an LDEERR report has no usable window but still ends the node's reports)."""
        seq &= SEQ_MOD - 1
        slot = seq % self.capacity
        if self._seq[slot] == seq and slot in self._open:
            self._final_rx[slot].add(int(rx))

    def set_receiver_down(self, rx: int, down: bool) -> None:
        """A receiver that is down reports nothing: stop waiting for its links."""
        if down:
            self._rx_down.add(int(rx))
        else:
            self._rx_down.discard(int(rx))

    def _settled(self, slot: int) -> bool:
        """Every missing link of this superframe can no longer report."""
        if self._link_rx is None:
            return False
        seq = int(self._seq[slot])
        final = self._final_rx[slot]
        down = self._rx_down
        for rx, need, fresh in zip(self._receivers, self._rx_need, self._rx_fresh[slot], strict=True):
            if fresh == need or rx in down or rx in final:
                continue
            latest = self._rx_latest.get(rx)
            if latest is None or seq_diff(latest, seq) <= 0:
                return False
        return True

    # -- releasing -------------------------------------------------------------------------
    def poll(self, now_monotonic: float) -> list[Epoch]:
        """Release, in order, every leading superframe that is complete or past its deadline."""
        out: list[Epoch] = []
        while self._open:
            slot = self._open[0]
            if self._count[slot] == self.n_links or now_monotonic >= self._deadline[slot] or self._settled(slot):
                self._open.pop(0)
                out.append(self._emit(slot, now_monotonic))
            else:
                break
        return out

    def flush(self, now_monotonic: float | None = None) -> list[Epoch]:
        """Release everything still open (at shutdown, or per frame in replay)."""
        out = []
        while self._open:
            out.append(self._emit(self._open.pop(0), now_monotonic))
        return out

    @property
    def oldest_seq(self) -> int | None:
        """The superframe that must be released next (None when nothing is open)."""
        return int(self._seq[self._open[0]]) if self._open else None

    @property
    def pending(self) -> int:
        return len(self._open)

    def _unpack(self, slot: int) -> None:
        """Decode the raw payloads of `slot` into its windows and diagnostics, every link at once:
        the taps to complex64, each window aligned to `first_path_tap` (a shift only where a node
        placed it elsewhere, which `window.align_window` does link by link)."""
        raw = self._raw[slot]
        every = bool(raw.all())
        records = self._records[slot] if every else self._records[slot][raw]
        cir = records["taps"].astype(np.float32).view(np.complex64)[..., 0]
        fp_index = records["fp_index"]
        window_start = records["window_start_tap"].astype(np.int64)
        shift = (fp_index >> 6).astype(np.int64) - window_start - self.first_path_tap
        if shift.any():
            for k in np.flatnonzero(shift):
                cir[k] = align_window(cir[k].copy(), int(fp_index[k]), int(window_start[k]), self.first_path_tap)
        diag = np.empty(len(records), dtype=DIAG_DTYPE)
        for name in DIAG_FIELDS:
            diag[name] = rx_timestamps(records) if name == "rx_timestamp" else records[name]
        if every:
            self._cir[slot] = cir
            self._diag_records[slot] = diag
        else:
            self._cir[slot, raw] = cir
            self._diag_records[slot, raw] = diag

    def _emit(self, slot: int, now_monotonic: float | None = None) -> Epoch:
        if self._raw[slot].any():
            self._unpack(slot)
        mask = self._mask[slot].copy()
        cir = self._cir[slot].copy()
        diag = self._diag_records[slot].copy()
        age = self._age
        st_complete = int(self._count[slot] == self.n_links)
        if st_complete:
            # every link fresh (nearly every superframe): the hold policy below reduces to this,
            # without its thirty-odd masked numpy operations
            age[:] = 0
            self._held[:] = cir
            self._held_diag[:] = diag
            usable = mask.copy()
            degraded = False
        else:
            # hold policy, vectorised over links
            age[mask] = 0
            stale = ~mask
            age[stale & (age < AGE_NEVER)] += 1
            self._held[mask] = cir[mask]
            self._held_diag[mask] = diag[mask]
            holdable = stale & (age <= self.hold_frames)
            cir[holdable] = self._held[holdable]
            dead = stale & ~holdable
            cir[dead] = 0
            diag[stale] = 0
            usable = mask | holdable
            degraded = bool(dead.any())
        seq = int(self._seq[slot])
        self._last_emitted = seq
        self._seq[slot] = -1
        t_emit = float(now_monotonic if now_monotonic is not None else self._deadline[slot])
        t_last = float(self._t_last[slot]) if self._count[slot] else t_emit
        st = self.stats
        st.emitted += 1
        st.complete += st_complete
        st.degraded += int(degraded)
        if not st_complete:
            self.link_missing += stale
        return Epoch(
            seq=seq,
            t=float(self._t[slot]),
            cir=cir,
            link_mask=mask,
            age_frames=age.copy(),
            usable_mask=usable,
            degraded=degraded,
            diag=DiagRecords(diag),
            t_last_report_monotonic=t_last,
            t_emit_monotonic=t_emit,
        )


def epochs_from_recording(
    cir: np.ndarray,
    t: np.ndarray,
    *,
    link_mask: np.ndarray | None = None,
    seq: np.ndarray | None = None,
    diag: Mapping[str, np.ndarray] | None = None,
    hold_frames: int = 3,
    capacity: int = 16,
) -> Iterator[Epoch]:
    """Replay recorded frames through a RingBuffer, one superframe at a time.

    Links whose recorded mask is False are not fed, so the buffer applies the same missing-link
    policy the live run did; a recording made by `pcc record` (which starts with the acquisition)
    therefore replays to the same epochs, bit for bit. Recordings without a mask (simulated ones)
    count every link as fresh.
    """
    n, n_links = cir.shape[:2]
    ring = RingBuffer(n_links, capacity=capacity, hold_frames=hold_frames)
    mask = np.ones((n, n_links), dtype=bool) if link_mask is None else np.asarray(link_mask, dtype=bool)
    seqs = np.arange(n, dtype=np.int64) if seq is None else np.asarray(seq, dtype=np.int64)
    diag = diag or {}
    for i in range(n):
        s = int(seqs[i])
        ring.open(s, float(t[i]), float("inf"))
        ring.add_superframe(s, cir[i], mask[i], {name: arr[i] for name, arr in diag.items()}, 0.0)
        yield from ring.flush(0.0)
