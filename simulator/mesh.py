"""The passive mesh: per-link static channels, the people's effect, the DW1000 receiver.

For every superframe and link the window is rendered as
    h[k] = G(t) * e^{j theta} * (static[k] + shadow corrections[k] + echoes[k] + door[k]) + noise[k]
where the static part (line of sight, walls to order 2, scatterers, clutter) is computed once per
link on a 1/64-tap grid of window alignments, and only the paths the people (and a moving door)
change are rendered per frame (`Pulse.render`). The receiver then does what a DW1000 does with
each packet: its level control sets G from the window's own peak (up to a maximum gain), the noise
(part of it proportional to the signal, part thermal, correlated between neighbouring taps and
impulsive) is added, a leading-edge detector finds the first path against a threshold set from
STD_NOISE and the peak, and the 90-tap window is cut `first_path_tap` taps before floor(FP_INDEX/64)
of that detection. So a blocked direct path moves FP_INDEX and the window as on the real chip.
Reports are lost in bursts (a two-state chain per link), more often while a body blocks the link.
See simulator/README.md for every value and its source.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from scipy.signal import lfilter

from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.dataset import NodeInfo
from pcc.errors import UserError
from pcc.simulator.config import Person, Scenario, available_people, load_person, load_scenario, parse_link
from pcc.simulator.constants import (
    ACCUMULATOR_TAPS,
    FP_INDEX_SCALE,
    SPEED_OF_LIGHT_MPS,
    TAP_PERIOD_NS,
    WINDOW_TAPS,
)
from pcc.simulator.geometry import PathSet, static_paths
from pcc.simulator.liveliness import RoomLiveliness
from pcc.simulator.motion import PdrModel, Presence, Walk, Walker
from pcc.simulator.person import EchoGeometry, Segments
from pcc.simulator.pulse import Pulse
from pcc.simulator.session import Environment, door_angle_deg, environment

#: the window is rendered this many taps wider on each side, so the detector can move it
MARGIN_BEFORE_TAPS = 3
MARGIN_AFTER_TAPS = 12
WIDE_TAPS = WINDOW_TAPS + MARGIN_BEFORE_TAPS + MARGIN_AFTER_TAPS


@dataclass(frozen=True)
class Impairments:
    """Which receiver imperfections are on; tests switch them off to see the bare physics."""

    noise: bool = True
    alignment: bool = True  # random accumulator alignment and leading-edge jitter
    phase: bool = True  # random common phase per report
    gain_offsets: bool = True
    gain_drift: bool = True
    lost_reports: bool = True
    rxpacc_spread: bool = True
    #: per-packet level control (off: one gain per link, set from the empty room)
    level_control: bool = True
    #: FP_INDEX from the leading-edge detector (off: from the true line of sight)
    first_path_detector: bool = True

    @classmethod
    def none(cls) -> Impairments:
        return cls(**{f.name: False for f in fields(cls)})


@dataclass
class LinkReports:
    """What the mesh reports for n superframes; arrays (n, L, ...).

    cir: window in DW1000 accumulator units (float, not quantised), common phase applied;
    fp_index: FP_INDEX, 10.6 fixed point, absolute accumulator position;
    window_start_tap: absolute tap of window index 0; rxpacc, std_noise, lde_threshold: registers;
    lost: the report never arrives. Simulator ground truth, no chip reports these:
    los_tap: window position (taps, fractional) of the line-of-sight path;
    present (n,): the labelled person is in the room; others_position (n, K, 2): the other walkers;
    others_present (n, K): each other walker is in the room (`people` counts everyone);
    los_block_db: how deeply the bodies shadow each link's line of sight;
    clean, empty: the window before common phase and noise, with and without the people
    (only when asked for: `reports(walk, with_clean=True)`).
    """

    cir: np.ndarray
    fp_index: np.ndarray
    window_start_tap: np.ndarray
    rxpacc: np.ndarray
    std_noise: np.ndarray
    lde_threshold: np.ndarray
    lost: np.ndarray
    los_tap: np.ndarray
    present: np.ndarray | None = None
    others_position: np.ndarray | None = None
    others_present: np.ndarray | None = None
    los_block_db: np.ndarray | None = None
    clean: np.ndarray | None = None
    empty: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.cir)

    @property
    def people(self) -> np.ndarray:
        """(n,) uint8: how many people are in the room at each frame, the labelled one included."""
        n = np.zeros(len(self.cir), np.int64) if self.present is None else self.present.astype(np.int64)
        if self.others_present is not None and self.others_present.size:
            n = n + self.others_present.sum(axis=1)
        return n.astype(np.uint8)


@dataclass
class _Mover:
    """A body in the room: who, the segment index sized for their radius, when they are there."""

    person: Person
    segments: Segments
    walker: Walker | None = None
    presence: Presence | None = None  # None: always in the room


class MeshSimulator:
    """One scenario, one session, one person (or nobody), one seed: walks, reports, PDR velocity.

    `reports` and `pdr_velocity` carry state (gain drift, lost-report chains, the other walkers,
    PDR drift, random streams): call them on consecutive walks in order and the result is one
    continuous recording. `person=None` is the empty room (the walk is then only the clock);
    `others` adds unlabelled walkers; `absent_fraction` lets the person leave and come back,
    `others_absent_fraction` the other walkers too (each on its own schedule); `other_people`
    says who they are (default: the cast in turn after P0, so P1, P2, P0, ...).
    """

    #: frames per inner block: keeps the per-path temporaries in cache
    BLOCK_FRAMES = 128

    def __init__(
        self,
        scenario: Scenario | str,
        person: Person | str | None,
        seed: int = 0,
        *,
        links: list[str] | None = None,
        impairments: Impairments | None = None,
        session: int = 0,
        others: int = 0,
        absent_fraction: float = 0.0,
        others_absent_fraction: float = 0.0,
        other_people: Sequence[Person | str] | None = None,
    ) -> None:
        if int(others) < 0:
            raise UserError(f"--others must be >= 0, got {others}")
        self.reference_scenario = load_scenario(scenario)
        self.environment: Environment = environment(self.reference_scenario, int(session))
        self.scenario = self.environment.scenario
        self.session = int(session)
        self.person = None if person is None or person == "none" else load_person(person)
        self.seed = int(seed)
        self.impairments = impairments or Impairments()
        self.radio = self.scenario.radio
        self.links = list(links) if links is not None else list(self.scenario.links)
        try:
            self._pairs = [parse_link(link) for link in self.links]
            for tx, rx in self._pairs:
                self.scenario.node(tx), self.scenario.node(rx)
        except (ValueError, KeyError) as exc:
            raise UserError(f"links {self.links}: each must be 'tx-rx' of two nodes of scenario {self.scenario.name!r} ({exc})") from exc
        self.presence = Presence(0.0 if self.person is None else absent_fraction, seed=self.seed)
        self.first_path_tap = int(self.radio.first_path_tap)
        self.pulse = Pulse(self.radio)
        self.wavelength_m = SPEED_OF_LIGHT_MPS / self.radio.carrier_hz
        self.paths: list[PathSet] = [static_paths(self.scenario, tx, rx) for tx, rx in self._pairs]
        self.los_delay_ns = np.array([p.delay_ns[0] for p in self.paths])
        self.liveliness = RoomLiveliness(self.scenario, self._pairs, self.los_delay_ns, self.pulse, WIDE_TAPS,
                                         MARGIN_BEFORE_TAPS, seed=self.seed)
        for paths in self.paths:  # the tail's moving share is rendered per frame, the rest is static
            diffuse = np.array([k.startswith("diffuse:") for k in paths.kind])
            paths.amplitude[diffuse] *= self.liveliness.static_diffuse_factor
        self._build_static_tables()
        self._build_shadow_index()
        self.echo_geometry = EchoGeometry(self.scenario, self._pairs)
        self._gains()
        # each link's run of accumulator taps where a share of the impulsive noise falls (hardware)
        self._spur_run_tap = np.array([np.random.default_rng([self.radio.gain_offset_seed, zlib.crc32(link.encode()), 0x5B])
                                       .integers(0, ACCUMULATOR_TAPS - self.radio.noise_impulse_fixed_taps)
                                       for link in self.links])
        self._rng = np.random.default_rng([self.seed, 0x51])
        self._pdr = PdrModel(self.person, seed=self.seed) if self.person is not None else None
        self._drift_state = np.zeros(len(self.links))
        self._loss_state = np.zeros(len(self.links), dtype=bool)
        self._frames_done = 0
        cast = available_people()
        who = list(other_people) if other_people is not None else [cast[(k + 1) % len(cast)] for k in range(int(others))]
        if len(who) != int(others):
            raise UserError(f"other_people names {len(who)} people for --others {others}")
        self._others = [self._mover(load_person(p), Presence(others_absent_fraction, seed=self.seed, stream=k + 1,
                                                             option="--others-absent-fraction"))
                        for k, p in enumerate(who)]
        self.others_absent_fraction = float(others_absent_fraction)

    # ----------------------------------------------------------------- construction
    @property
    def nodes(self) -> list[NodeInfo]:
        return self.scenario.node_infos

    @property
    def n_others(self) -> int:
        return len(self._others)

    def _mover(self, person: Person, presence: Presence | None = None) -> _Mover:
        return _Mover(person, Segments(self._seg_start, self._seg_end, self.wavelength_m, person.body.radius_m),
                      presence=presence)

    def _offset_range(self) -> tuple[float, float]:
        """Window positions the line-of-sight path can take: o = fpt + lead - e + frac."""
        r = self.radio
        base = self.first_path_tap + r.leading_edge_lead_taps
        jit = 4.0 * r.leading_edge_jitter_taps
        return base - jit - 0.02, base + jit + 1.02

    def _build_static_tables(self) -> None:
        q = Pulse.STEPS_PER_TAP
        lo, hi = self._offset_range()
        self._grid_lo = lo
        self._grid = lo + np.arange(int(np.ceil((hi - lo) * q)) + 1) / q
        G = len(self._grid)
        tables = []
        for paths, los in zip(self.paths, self.los_delay_ns, strict=True):
            excess = (paths.delay_ns - los) / TAP_PERIOD_NS  # (P,)
            rows = np.repeat(np.arange(G), len(excess))
            pos = (self._grid[:, None] + MARGIN_BEFORE_TAPS + excess[None, :]).ravel()
            amp = np.tile(paths.amplitude, G)
            tables.append(self.pulse.render(G, WIDE_TAPS, rows, pos, amp))
        self._static = np.array(tables).astype(np.complex64)  # (L, G, WIDE_TAPS)

    def _build_shadow_index(self) -> None:
        starts, ends, seg_path = [], [], []
        path_link, path_excess, path_amp = [], [], []
        offset = 0
        los = []
        for li, (paths, los_ns) in enumerate(zip(self.paths, self.los_delay_ns, strict=True)):
            starts.append(paths.seg_start)
            ends.append(paths.seg_end)
            seg_path.append(paths.seg_path + offset)
            path_link.append(np.full(len(paths), li))
            path_excess.append((paths.delay_ns - los_ns) / TAP_PERIOD_NS)
            path_amp.append(paths.amplitude)
            los.append(offset)
            offset += len(paths)
        self._seg_start, self._seg_end = np.concatenate(starts), np.concatenate(ends)
        radius = self.person.body.radius_m if self.person is not None else 0.2
        self._segments = Segments(self._seg_start, self._seg_end, self.wavelength_m, radius)
        self._seg_path = np.concatenate(seg_path)
        self._path_link = np.concatenate(path_link)
        self._path_excess = np.concatenate(path_excess)
        self._path_amp = np.concatenate(path_amp)
        self._n_paths = offset
        self._is_los = np.zeros(offset, dtype=bool)
        self._is_los[los] = True

    def _gains(self) -> None:
        """Each link's gain offset: hardware (sigma 1 dB, the same in every recording of the mesh)
        plus the session's per-node offsets. It acts on the received signal, before the receiver's
        level control, which takes it out as the chip's does (up to the maximum gain). Also the
        level control's maximum gain and the fixed gain (the empty room's) used without it."""
        r = self.radio
        nominal = int(np.argmin(np.abs(self._grid - (self.first_path_tap + r.leading_edge_lead_taps + 0.5))))
        self._empty_peak = np.abs(self._static[:, nominal, :]).max(axis=1)
        offset_db = np.zeros(len(self.links))
        if self.impairments.gain_offsets:
            for i, link in enumerate(self.links):
                # the offset belongs to the hardware (the pair of nodes), not to the recording
                h = zlib.crc32(link.encode())
                offset_db[i] = np.random.default_rng([r.gain_offset_seed, h]).normal(0.0, r.gain_offset_db_sigma)
        node_db = self.environment.node_gain_db
        offset_db = offset_db + np.array([node_db.get(tx, 0.0) + node_db.get(rx, 0.0) for tx, rx in self._pairs])
        self.gain_offset_db = offset_db
        self._offset = 10 ** (offset_db / 20)
        # the strongest sampled peak a unit path can give, and the gain that puts a free-space
        # path of agc_range_m at the target: beyond it the level control has no gain left
        unit_peak = float(np.abs(self.pulse(np.linspace(-2, 8, 2001))).max())
        self._g_max = r.agc_peak_acc / (unit_peak * self.wavelength_m / (4 * np.pi * r.agc_range_m))
        self._g_fixed = np.minimum(r.agc_peak_acc / (self._empty_peak * self._offset), self._g_max)
        self._gain = self._g_fixed * self._offset

    @property
    def agc_gain(self) -> np.ndarray:
        """(L,) accumulator units per unit of free-space amplitude of the empty room, before drift,
        RXPACC and liveliness (the level control's gain when nobody is there, offset included)."""
        return self._gain.copy()

    # ----------------------------------------------------------------- motion
    def walker(self, rate_hz: float = SUPERFRAME_RATE_HZ) -> Walker:
        """The person's endless walk for this seed (with nobody in the room: only the clock)."""
        return Walker(self.scenario.zone, self.person or load_person("P0"), rate_hz=rate_hz, seed=self.seed)

    def pdr_velocity(self, walk: Walk) -> np.ndarray:
        """(n, 2) float32: the foot-PDR velocity estimate for these frames (continues its drift)."""
        if self._pdr is None:
            raise UserError("there is no foot PDR in an empty room (--person none)")
        return self._pdr.velocity(walk)

    def present(self, walk: Walk) -> np.ndarray:
        """(n,) bool: the labelled person is in the room at these frames."""
        if self.person is None:
            return np.zeros(len(walk), dtype=bool)
        return self.presence.present(walk.t_s)

    # ----------------------------------------------------------------- channel
    def shadow_factors(self, xy: np.ndarray, mover: _Mover | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frame, global path, field factor) of every static path the body at xy (F, 2) disturbs."""
        segments, body = (self._segments, self.person.body) if mover is None else (mover.segments, mover.person.body)
        f, s, e = segments.shadow(np.asarray(xy, dtype=float), body)
        if len(f) == 0:
            return f, s, e
        key = f.astype(np.int64) * self._n_paths + self._seg_path[s]
        order = np.argsort(key, kind="stable")
        key, e = key[order], e[order]
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        prod = np.multiply.reduceat(e, first)
        k = key[first]
        return k // self._n_paths, k % self._n_paths, prod

    def path_gain(self, link: str, kind: str, xy: tuple[float, float]) -> complex:
        """Field factor of one static path of `link` with the person standing at xy (1 = untouched)."""
        li = self.links.index(link)
        local = self.paths[li].index(kind)
        gidx = int(np.flatnonzero(self._path_link == li)[local])
        _, p, e = self.shadow_factors(np.array([xy], dtype=float))
        hit = np.flatnonzero(p == gidx)
        return complex(e[hit[0]]) if len(hit) else 1.0 + 0j

    def _alignment(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nominal fp_index (n, L), window start tap (n, L), LOS window position o (n, L): where
        the window would sit if the first path were the line of sight."""
        r, L = self.radio, len(self.links)
        if self.impairments.alignment:
            a = r.first_path_abs_tap + r.first_path_abs_spread_taps * self._rng.standard_normal((n, L))
            e = np.clip(self._rng.standard_normal((n, L)), -4, 4) * r.leading_edge_jitter_taps
        else:
            a = np.full((n, L), r.first_path_abs_tap)
            e = np.zeros((n, L))
        fp = np.rint((a - r.leading_edge_lead_taps + e) * FP_INDEX_SCALE).astype(np.int64)
        start = fp // FP_INDEX_SCALE - self.first_path_tap
        return fp, start, a - start

    def _body_paths(self, walk: Walk, frames: np.ndarray, o: np.ndarray, mover: _Mover | None, block: np.ndarray,
                    out: list) -> None:
        """Paths one body changes in the (wide) windows of `frames` (indices into the block):
        shadowed static paths (rendered as (E - 1) x path) and its echoes. Also records how deeply
        it shadows each link's line of sight into `block` (n, L, dB)."""
        if len(frames) == 0:
            return
        L = len(self.links)
        person = self.person if mover is None else mover.person
        w = walk[frames]
        fr, gp, e = self.shadow_factors(w.position, mover)
        li = self._path_link[gp]
        frame = frames[fr]
        out.append((frame * L + li, o[frame, li] + MARGIN_BEFORE_TAPS + self._path_excess[gp], self._path_amp[gp] * (e - 1.0)))
        los = self._is_los[gp]
        if los.any():
            depth = -20 * np.log10(np.maximum(np.abs(e[los]), 1e-6))
            np.maximum.at(block, (frame[los], li[los]), depth)
        delay, a_echo = self.echo_geometry.echoes(
            w.position, w.heading_rad, person.body, limb_phase=w.gait_phase,
            limb_activity=np.clip(w.speed_mps / person.gait.preferred_speed_mps, 0, 1.5),
        )
        V = delay.shape[2]
        excess = (delay - self.los_delay_ns[None, :, None]) / TAP_PERIOD_NS
        rows = (frames[:, None] * L + np.arange(L)[None, :]).ravel()
        out.append((np.repeat(rows, V), (o[frames][:, :, None] + MARGIN_BEFORE_TAPS + excess).ravel(), a_echo.ravel()))

    def _door_moves(self, t_s: np.ndarray) -> bool:
        """The door is open at some of these times (so it adds a path)."""
        change = self.environment.door
        if change is None or self.scenario.door is None or change.state == "closed":
            return False
        return bool(np.any(door_angle_deg(change, t_s) > 0))

    def _door_paths(self, t_s: np.ndarray, o: np.ndarray, out: list) -> None:
        """The door leaf as a point reflector at its centre, RCS x sin^2(opening), per frame."""
        change, door = self.environment.door, self.scenario.door
        if not self._door_moves(t_s):
            return
        ang = np.radians(door_angle_deg(change, t_s))
        n, L = o.shape
        phi = np.radians(door.closed_towards_deg) + np.sign(door.opens_deg) * ang
        s = np.stack([door.hinge_x + 0.5 * door.width_m * np.cos(phi), door.hinge_y + 0.5 * door.width_m * np.sin(phi),
                      np.full(n, door.z_m)], axis=1)  # (n, 3)
        tx = np.array([[self.scenario.node(a).x, self.scenario.node(a).y, self.scenario.node(a).z] for a, _ in self._pairs])
        rx = np.array([[self.scenario.node(b).x, self.scenario.node(b).y, self.scenario.node(b).z] for _, b in self._pairs])
        d1 = np.linalg.norm(s[:, None, :] - tx[None], axis=2)
        d2 = np.linalg.norm(rx[None] - s[:, None, :], axis=2)
        delay_ns = (d1 + d2) / SPEED_OF_LIGHT_MPS * 1e9
        amp = (-np.sqrt(door.rcs_m2) * np.sin(ang)[:, None] * self.wavelength_m / ((4 * np.pi) ** 1.5 * d1 * d2)
               * np.exp(-2j * np.pi * self.radio.carrier_hz * delay_ns * 1e-9))
        excess = (delay_ns - self.los_delay_ns[None, :]) / TAP_PERIOD_NS
        out.append((np.arange(n * L), (o + MARGIN_BEFORE_TAPS + excess).ravel(), amp.ravel()))

    def _noise(self, n: int, L: int, K: int, first_tap: np.ndarray | None = None,
               runs: np.ndarray | None = None) -> np.ndarray:
        """Unit noise (per I/Q component) of the accumulator: impulsive (a fraction of taps gets a
        larger noise, heavier tails than a Gaussian; a share of those on a fixed run of accumulator
        taps per link) and correlated between neighbouring taps (a 2-tap filter, the receiver's
        bandwidth), as the real captures show. `first_tap` (n, L): the accumulator tap of each
        window's first sample (default 0); `runs` (L,): the links' fixed runs (default all links')."""
        r = self.radio
        w = self._rng.standard_normal((n, L, 2 * (K + 1)), dtype=np.float32).view(np.complex64)
        if r.noise_impulse_prob > 0 and w.size:
            p_free = r.noise_impulse_prob * (1.0 - r.noise_impulse_fixed_share)
            k = int(self._rng.binomial(w.size, p_free))
            w.reshape(-1)[self._rng.integers(w.size, size=k)] *= np.float32(r.noise_impulse_scale)
            if r.noise_impulse_fixed_share > 0:
                start = np.zeros((n, L), np.int64) if first_tap is None else np.asarray(first_tap, np.int64)
                runs = self._spur_run_tap if runs is None else np.asarray(runs)
                run = (start[..., None] - 1 + np.arange(K + 1)[None, None, :]) - runs[None, :, None]
                on = (run >= 0) & (run < r.noise_impulse_fixed_taps)
                p_run = min(1.0, r.noise_impulse_prob * r.noise_impulse_fixed_share * ACCUMULATOR_TAPS / r.noise_impulse_fixed_taps)
                hit = np.flatnonzero(on)
                hit = hit[self._rng.uniform(size=len(hit)) < p_run]
                w.reshape(-1)[hit] *= np.float32(r.noise_impulse_scale)
            w *= np.float32(1.0 / np.sqrt(1 - r.noise_impulse_prob + r.noise_impulse_prob * r.noise_impulse_scale**2))
        b = np.float32(r.noise_tap_filter)
        if b == 0:
            return w[:, :, 1:]
        out = w[:, :, 1:] + b * w[:, :, :-1]
        out *= np.float32(1.0 / np.sqrt(1.0 + b * b))
        return out

    def _spurs(self, first_tap: np.ndarray, K: int, signal_sigma: np.ndarray, thermal_sigma: np.ndarray) -> np.ndarray:
        """(n, L, K) complex64: the accumulator's fixed spurs, extra noise on every
        `noise_spur_period_taps`-th accumulator tap (in the captures: tap 63 k, 3-9 dB over the
        noise, more where the thermal noise dominates), at its place in each window."""
        r = self.radio
        n, L = first_tap.shape
        out = np.zeros((n, L, K), np.complex64)
        if r.noise_spur_signal_power == 0 and r.noise_spur_thermal_power == 0:
            return out
        period = r.noise_spur_period_taps
        sigma = np.sqrt(r.noise_spur_signal_power * signal_sigma**2 + r.noise_spur_thermal_power * thermal_sigma**2)
        first = (-np.asarray(first_tap, np.int64)) % period  # the first spur tap of each window
        for j in range(0, K, period):
            k = first + j
            on = k < K
            f, li = np.nonzero(on)
            v = (self._rng.standard_normal(len(f)) + 1j * self._rng.standard_normal(len(f))) * sigma[f, li]
            out[f, li, k[f, li]] = v.astype(np.complex64)
        return out

    def noise_samples(self, n: int, taps: tuple[int, int] = (100, 700), link: int = 0) -> np.ndarray:
        """(n, taps) complex64: the receiver's noise as it is added to accumulator taps [a, b) of
        `link`'s empty-room reports, spurs included (for the calibration against the real
        captures' noise region)."""
        r = self.radio
        a, b = taps
        first = np.full((n, 1), a, np.int64)
        g_rx = float(self._g_fixed[link])
        signal_sigma = np.full((n, 1), r.noise_sigma_acc)
        thermal_sigma = np.full((n, 1), r.noise_floor_sigma_acc * g_rx / self._g_max)
        sigma = np.sqrt(signal_sigma**2 + thermal_sigma**2).astype(np.float32)
        w = self._noise(n, 1, b - a, first, self._spur_run_tap[link: link + 1]) * sigma[:, :, None]
        w += self._spurs(first, b - a, signal_sigma, thermal_sigma)
        return w[:, 0]

    def _detect(self, mag: np.ndarray, std_noise: np.ndarray, start0: np.ndarray, fp_nominal: np.ndarray):
        """The chip's leading-edge detection on |window| (n, L, WIDE): the threshold is
        max(NTM x STD_NOISE, fraction x peak); FP_INDEX is the first crossing, searching back from
        the peak, interpolated between taps, plus the fitted offset and jitter. Returns fp_index,
        the window shift (taps, relative to the nominal start) and the threshold register."""
        r = self.radio
        n, L, K = mag.shape
        peak_idx = mag.argmax(axis=2)
        peak = np.take_along_axis(mag, peak_idx[..., None], axis=2)[..., 0]
        thr = np.maximum(r.lde_noise_multiplier * std_noise, r.lde_peak_fraction * peak)
        if not self.impairments.first_path_detector:
            return fp_nominal, np.zeros((n, L), dtype=np.int64), thr
        k = np.arange(K)
        ok = (mag >= thr[..., None]) & (k >= (peak_idx - r.lde_search_back_taps)[..., None]) & (k <= peak_idx[..., None])
        has = ok.any(axis=2)
        first = np.where(has, ok.argmax(axis=2), peak_idx)
        at = np.take_along_axis(mag, first[..., None], axis=2)[..., 0]
        before = np.take_along_axis(mag, np.maximum(first - 1, 0)[..., None], axis=2)[..., 0]
        frac = np.clip((thr - before) / np.maximum(at - before, 1e-9), 0.0, 1.0)
        pos = first - 1 + frac + r.lde_offset_taps
        if self.impairments.alignment:
            pos = pos + np.clip(self._rng.standard_normal((n, L)), -4, 4) * r.leading_edge_jitter_taps
        abs_tap = start0 - MARGIN_BEFORE_TAPS + pos
        lo = (start0 - MARGIN_BEFORE_TAPS + self.first_path_tap) * FP_INDEX_SCALE
        hi = (start0 + MARGIN_AFTER_TAPS + self.first_path_tap + 1) * FP_INDEX_SCALE - 1
        fp = np.clip(np.rint(abs_tap * FP_INDEX_SCALE).astype(np.int64), lo, hi)
        shift = fp // FP_INDEX_SCALE - self.first_path_tap - start0
        return fp, shift, thr

    def _losses(self, n: int, block_db: np.ndarray) -> np.ndarray:
        """Lost reports (n, L): per link a two-state chain (Gilbert 1960): a lossy state entered with
        a probability that grows with the square of the line of sight's shadow depth (full at
        loss_block_db), left after on average
        loss_burst_frames frames; it loses every report while it lasts."""
        r = self.radio
        p_exit = 1.0 / r.loss_burst_frames

        def enter(p: float) -> float:
            return p * p_exit / (1.0 - p) if p < 1 else 1.0

        w = np.clip(block_db / r.loss_block_db, 0.0, 1.0) ** 2  # a shallow shadow hardly matters
        p_enter = enter(r.lost_report_prob) + (enter(r.lost_report_prob_blocked) - enter(r.lost_report_prob)) * w
        u = self._rng.uniform(size=(n, len(self.links)))
        stay = u >= p_exit
        start = u < p_enter
        out = np.empty((n, len(self.links)), dtype=bool)
        state = self._loss_state
        for i in range(n):
            state = np.where(state, stay[i], start[i])
            out[i] = state
        self._loss_state = state
        return out

    def reports(self, walk: Walk | None, *, n_frames: int | None = None, with_clean: bool = False) -> LinkReports:
        """Reports of every link for the frames of `walk` (None: nobody labelled, for n_frames)."""
        imp, r = self.impairments, self.radio
        n = len(walk) if walk is not None else int(n_frames or 0)
        rate = 40.0 if walk is None else walk.rate_hz
        L, K = len(self.links), WINDOW_TAPS
        t_s = walk.t_s if walk is not None else (self._frames_done + np.arange(n)) / rate
        fp0, start0, o = self._alignment(n)
        g = np.clip(np.rint((o - self._grid_lo) * Pulse.STEPS_PER_TAP).astype(np.intp), 0, len(self._grid) - 1)
        empty = self._static[np.arange(L)[None, :], g]  # (n, L, WIDE)
        live = self.liveliness
        if n and live.active:  # the lively room's own motions belong to the empty room
            empty = empty.copy()
            for b0 in range(0, n, self.BLOCK_FRAMES):
                b1 = min(n, b0 + self.BLOCK_FRAMES)
                parts: list = []
                live.mover_paths(t_s[b0:b1], o[b0:b1], parts)
                if parts:
                    rows, pos, amp = (np.concatenate(x) for x in zip(*parts, strict=True))
                    empty[b0:b1] += self.pulse.render((b1 - b0) * L, WIDE_TAPS, rows, pos, amp).reshape(b1 - b0, L, WIDE_TAPS)
                if live.has_dynamic:
                    empty[b0:b1] += live.dynamic_windows(o[b0:b1])
        present = self.present(walk) if walk is not None else np.zeros(n, dtype=bool)
        others_xy = np.zeros((n, len(self._others), 2))
        others_present = np.ones((n, len(self._others)), dtype=bool)
        other_walks = []
        for k, mover in enumerate(self._others):
            if mover.walker is None:
                mover.walker = Walker(self.scenario.zone, mover.person, rate_hz=rate, seed=self.seed, stream=k + 1)
            ow = mover.walker.next(n)
            other_walks.append(ow)
            others_xy[:, k] = ow.position
            if mover.presence is not None:
                others_present[:, k] = mover.presence.present(t_s)
        block_db = np.zeros((n, L))
        clean = empty
        door = self._door_moves(t_s)
        if n and (present.any() or other_walks or door):
            clean = empty.copy()
            for b0 in range(0, n, self.BLOCK_FRAMES):
                b1 = min(n, b0 + self.BLOCK_FRAMES)
                nb = b1 - b0
                parts: list = []
                ob = o[b0:b1]
                bd = block_db[b0:b1]
                if walk is not None and self.person is not None:
                    self._body_paths(walk[b0:b1], np.flatnonzero(present[b0:b1]), ob, None, bd, parts)
                for k, (mover, ow) in enumerate(zip(self._others, other_walks, strict=True)):
                    self._body_paths(ow[b0:b1], np.flatnonzero(others_present[b0:b1, k]), ob, mover, bd, parts)
                if door:
                    self._door_paths(t_s[b0:b1], ob, parts)
                if parts:
                    rows, pos, amp = (np.concatenate(x) for x in zip(*parts, strict=True))
                    clean[b0:b1] += self.pulse.render(nb * L, WIDE_TAPS, rows, pos, amp).reshape(nb, L, WIDE_TAPS)

        # the received level: the link's offset and a slow drift, before the receiver; then the level
        # control: the window's peak to the target (up to the maximum gain), with a per-packet error,
        # the liveliness' gain steps, and the accumulated preamble symbols
        rxpacc = np.full((n, L), r.rxpacc_nominal, dtype=np.int64)
        if imp.rxpacc_spread and n:
            spread = self._rng.uniform(size=(n, L)) < r.rxpacc_spread_prob
            rxpacc[spread] += self._rng.choice([-2, -1, 1], size=int(spread.sum()))
        peak_clean = np.abs(clean).max(axis=2) if n else np.zeros((n, L))
        received = np.broadcast_to(self._offset, (n, L))
        if imp.gain_drift and n:
            rho = np.exp(-1.0 / (rate * r.gain_drift_tau_s))
            w = self._rng.standard_normal((n, L)) * r.gain_drift_db_sigma * np.sqrt(1 - rho**2)
            drift_db, zf = lfilter([1.0], [1.0, -rho], w, axis=0, zi=(rho * self._drift_state)[None, :])
            self._drift_state = drift_db[-1]
            received = received * 10 ** (drift_db / 20)
        if imp.level_control:
            g_rx = np.minimum(r.agc_peak_acc / np.maximum(peak_clean * received, 1e-12), self._g_max)
            gain = g_rx * received
            if n:
                gain = gain * 10 ** ((self._rng.standard_normal((n, L)) * r.agc_error_db_sigma + live.gain_steps_db(n)) / 20)
        else:
            g_rx = np.broadcast_to(self._g_fixed, (n, L))
            gain = g_rx * received
        gain = gain * (rxpacc / r.rxpacc_nominal)
        gain32 = gain.astype(np.float32)[:, :, None]
        clean = np.multiply(clean, gain32, dtype=np.complex64)
        if with_clean:
            empty = np.multiply(empty, gain32, dtype=np.complex64)
        cir = clean
        if imp.phase and n:
            theta = self._rng.uniform(0, 2 * np.pi, size=(n, L))
            cir = cir * np.exp(1j * theta).astype(np.complex64)[:, :, None]
        # noise: a part that follows the signal's level in the accumulator, and the thermal noise
        # of the receiver times the gain (at most noise_floor_sigma_acc, at the maximum gain)
        signal_part = r.noise_sigma_acc * gain * peak_clean / r.agc_peak_acc
        thermal = r.noise_floor_sigma_acc * (g_rx / self._g_max) * np.sqrt(rxpacc / r.rxpacc_nominal)
        noise_sigma = np.sqrt(signal_part**2 + thermal**2)
        if imp.noise and n:
            first_tap = start0 - MARGIN_BEFORE_TAPS
            noise = self._noise(n, L, WIDE_TAPS, first_tap)
            noise *= noise_sigma.astype(np.float32)[:, :, None]
            noise += self._spurs(first_tap, WIDE_TAPS, signal_part, thermal)
            rms = np.sqrt(np.mean(noise.real**2 + noise.imag**2, axis=2))
            cir = cir + noise
        else:
            cir = np.array(cir, dtype=np.complex64, copy=True)
            rms = noise_sigma * np.sqrt(2.0)
        std_noise = np.clip(np.rint(rms / r.std_noise_ratio), 0, 65535).astype(np.uint16)
        fp, shift, thr = self._detect(np.abs(cir), std_noise.astype(np.float64), start0, fp0)
        lde = np.clip(np.rint(thr), 0, 65535).astype(np.uint16)
        take = (MARGIN_BEFORE_TAPS + shift)[:, :, None] + np.arange(K)[None, None, :]
        cut = lambda x: np.take_along_axis(x, take, axis=2)  # noqa: E731
        lost = np.zeros((n, L), dtype=bool)
        if imp.lost_reports and n:
            lost = self._losses(n, block_db)
        self._frames_done += n
        return LinkReports(
            cir=cut(cir),
            fp_index=fp.astype(np.uint16),
            window_start_tap=(start0 + shift).astype(np.int16),
            rxpacc=rxpacc.astype(np.uint16),
            std_noise=std_noise,
            lde_threshold=lde,
            lost=lost,
            los_tap=(o - shift).astype(np.float32),
            present=present,
            others_position=others_xy,
            others_present=others_present,
            los_block_db=block_db.astype(np.float32),
            clean=cut(clean) if with_clean else None,
            empty=cut(empty) if with_clean else None,
        )
