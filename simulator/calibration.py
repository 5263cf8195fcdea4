"""Statistics of real DW1000 captures and of the simulator, side by side.

The real captures (`../shared/real-dw1000/`, channel 3, 128-symbol preamble) give the 1016-tap
accumulator magnitude, FP_INDEX, RXPACC, STD_NOISE and the LDE threshold of each packet: three
line-of-sight setups (2, 4.55, 8.41 m) and one blocked path (12.79 m). The simulator's windows
are compared with the same 90-tap window cut from each real capture, on the statistics that
decide what a network sees: the pulse's shape and width around the first path, where the peak
sits relative to FP_INDEX, peak-to-noise ratio, multipath tail, accumulator magnitudes, RXPACC;
the level control (the line-of-sight peak over distance; peak and STD_NOISE of the blocked path);
the leading-edge detector (where the peak sits after a blocked first path); and the noise
(correlation between neighbouring taps, heavy tails), from the captures' taps 100-700, which lie
before the first path and hold only noise.

The tail and liveliness statistics (`tail_stats`, `spur_stats`) answer how far the multipath
reaches above the noise, how fast it decays, how spread it is, and how much an empty room's
windows move from frame to frame: one code for the captures and the simulator, each link (or
capture) on its own, with the noise's share taken out (its level from STD_NOISE).

    python -m pcc.simulator.calibration            # prints the tables that simulator/README.md quotes
    python -m pcc.simulator.calibration fit-pulse  # refits the pulse components (slow; prints TOML)
"""

from __future__ import annotations

import csv
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pcc.constants import FIRST_PATH_TAP
from pcc.simulator.config import Scenario, load_person, load_scenario
from pcc.simulator.constants import FP_INDEX_SCALE, TAP_PERIOD_NS, WINDOW_TAPS

#: the repository root's sibling `shared/real-dw1000` (as in CI: ../shared next to the clone)
REAL_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "real-dw1000"
LOS_FILES = ("2m_loscalibration_c3.csv", "4.55m_los_c3.csv", "8.41m_los_c3.csv")
NLOS_FILES = ("12.79m_nlos_c3.csv",)
#: taps of the real accumulator that hold only noise (before the first path at about 748)
NOISE_TAPS = (100, 700)
SHAPE_OFFSETS = np.arange(-3, 11)
TAIL_FIT_TAPS = (6, 40)
TAIL_LEVEL_TAPS = (20, 60)
#: rms noise magnitude per STD_NOISE unit (the captures' noise region: 2.05-2.16 on line of sight)
NOISE_RMS_PER_STD_NOISE = 2.03
#: the tail reaches as far as its 5-tap mean power stays this far above the noise (dB), from +10 taps
REACH_OVER_NOISE_DB = 3.0
TAIL_OVER_NOISE_TAPS = (20, 80)
#: a strong tap: mean power at least this far above the noise (dB)
STRONG_TAP_DB = 10.0


@dataclass
class Windows:
    """Magnitude windows aligned like the dataset: index `first_path_tap` = floor(FP_INDEX / 64)."""

    mag: np.ndarray  # (N, 90)
    fp_frac: np.ndarray  # (N,) FP_INDEX / 64 - floor(FP_INDEX / 64)
    std_noise: np.ndarray  # (N,)
    rxpacc: np.ndarray  # (N,)
    first_path_tap: int
    lde_threshold: np.ndarray | None = None  # (N,)
    noise: np.ndarray | None = None  # (N, T) noise-only magnitudes


@dataclass
class LosStats:
    n: int
    peak_acc: float
    peak_after_fp_taps: float
    peak_after_fp_std_taps: float
    main_lobe_taps: float
    peak_to_noise_db: float
    std_noise_acc: float
    tail_slope_db_per_ns: float
    tail_level_db: float
    rxpacc: float
    shape: list[float]
    lde_threshold_over_std: float = float("nan")
    lde_threshold_over_peak: float = float("nan")
    first_path_over_peak: float = float("nan")


@dataclass
class NoiseStats:
    """Noise magnitudes: mean over rms (Rayleigh: 0.886), the fraction beyond 3 x rms (Rayleigh:
    0.0001), and the correlation of magnitudes between neighbouring taps (white: 0)."""

    n: int
    mean_over_rms: float
    beyond_3rms: float
    neighbour_corr: float


@dataclass
class TailStats:
    """One link's (or capture's) multipath tail and frame-to-frame variation, noise taken out.

    reach_ns: excess delay (taps ~ ns after floor(FP_INDEX/64)) where the tail's 5-tap mean power
    first falls below REACH_OVER_NOISE_DB over the noise, from +10 on (the window's end if never);
    over_noise_db: mean power over taps +20..+80 against the noise; decay_db_per_ns: the slope
    of `los_stats` (taps +6..+40); delay_spread_ns: rms delay spread of the noise-subtracted mean
    power profile (taps from -2 on whose power is 3 dB over the noise); strong_tap_cv: median over
    the strong taps (>= STRONG_TAP_DB over the noise) of std / mean of the magnitude over frames,
    the noise's variance (half its power) taken out; peak_cv: the same for the window's peak."""

    n: int
    reach_ns: float
    over_noise_db: float
    decay_db_per_ns: float
    delay_spread_ns: float
    strong_taps: int
    strong_tap_cv: float
    peak_cv: float


@dataclass
class SpurStats:
    """The noise region's fixed spurs: mean power on the accumulator taps 63 k (every 63rd tap)
    over the median tap's, and the share of taps beyond 3 x rms that fall on taps which exceed
    it again and again (in at least 3 % of the frames): fixed spurs, not independent impulses."""

    comb_over_noise_db: float
    repeat_share: float


def load_real(folder: Path = REAL_DIR, files: tuple[str, ...] = LOS_FILES, first_path_tap: int = FIRST_PATH_TAP) -> Windows:
    """Real captures, cut to the dataset's window (by default the line-of-sight ones)."""
    mags, frac, noise, rxpacc, thr, floor = [], [], [], [], [], []
    for name in files:
        with open(Path(folder) / name, newline="") as fh:
            reader = csv.DictReader(fh)
            for row in reader:
                fp = float(row["FP_INDEX"]) / FP_INDEX_SCALE
                tap = int(np.floor(fp))
                cir = np.array([float(row[f"CIR{i}"]) for i in range(1016)])
                start = tap - first_path_tap
                mags.append(cir[start : start + WINDOW_TAPS])
                frac.append(fp - tap)
                noise.append(float(row["STD_NOISE"]))
                rxpacc.append(float(row["RXPACC"]))
                thr.append(float(row["MAX_NOISE"]))
                floor.append(cir[NOISE_TAPS[0] : NOISE_TAPS[1]])
    return Windows(np.array(mags), np.array(frac), np.array(noise), np.array(rxpacc), first_path_tap,
                   np.array(thr), np.array(floor))


def simulated(scenario: Scenario | str = "office", frames: int = 200, seed: int = 0, radio_update: dict | None = None) -> Windows:
    """Empty-room windows of every link of the scenario (all line of sight in the office)."""

    sim = _sim(scenario, seed, radio_update)
    return _windows(sim, sim.reports(None, n_frames=frames))


def _sim(scenario: Scenario | str, seed: int, radio_update: dict | None, person: str = "P0"):
    from pcc.simulator.mesh import MeshSimulator

    scen = load_scenario(scenario)
    if radio_update:
        scen = scen.model_copy(update={"radio": scen.radio.model_copy(update=radio_update)})
    return MeshSimulator(scen, load_person(person), seed=seed)


def _windows(sim, rep, links: np.ndarray | None = None) -> Windows:
    keep = ~rep.lost
    if links is not None:
        keep &= links
    frac = (rep.fp_index / FP_INDEX_SCALE) % 1.0
    return Windows(
        np.abs(rep.cir[keep]), frac[keep], rep.std_noise[keep].astype(float), rep.rxpacc[keep].astype(float),
        sim.first_path_tap, rep.lde_threshold[keep].astype(float),
    )


def blocked_scenario(scenario: Scenario | str = "office", length_m: float = 12.79) -> Scenario:
    """The capture's blocked setup in the scenario's materials: one link `length_m` long across a
    room as wide as the office and long enough for it, nothing but walls, floor, ceiling and clutter."""
    from pcc.simulator.config import Node, Zone

    scen = load_scenario(scenario)
    sx, sy, sz = length_m + 3.2, scen.room.size_m[1], scen.room.size_m[2]
    nodes = [Node(id=0, role="transceiver", x=1.6, y=sy / 2, z=1.5), Node(id=1, role="transceiver", x=1.6 + length_m, y=sy / 2, z=1.5)]
    room = scen.room.model_copy(update={"size_m": (sx, sy, sz)})
    zone = Zone(x_m=(2.6, sx - 2.6), y_m=(sy / 2 - 1.0, sy / 2 + 1.0))
    return scen.model_copy(update={"room": room, "nodes": nodes, "links": ["0-1"], "zone": zone, "scatterers": [],
                                   "door": None, "changes": []})


def simulated_blocked(scenario: Scenario | str = "office", frames: int = 300, seed: int = 0, person: str = "P2",
                      length_m: float = 12.79, body_from_rx_m: float = 0.6) -> Windows:
    """The simulator's counterpart of the blocked-path capture: a link of the capture's length with
    the person standing across its line of sight `body_from_rx_m` in front of the receiver."""
    from pcc.simulator.mesh import MeshSimulator
    from pcc.simulator.motion import Walk

    scen = blocked_scenario(scenario, length_m)
    sim = MeshSimulator(scen, load_person(person), seed=seed)
    rx = scen.nodes[1]
    walk = Walk.standing((rx.x - body_from_rx_m, rx.y), n=frames, heading_rad=0.0)
    return _windows(sim, sim.reports(walk))


def simulated_noise(scenario: Scenario | str = "office", frames: int = 200, seed: int = 0) -> np.ndarray:
    """Magnitudes of the simulator's receiver noise over as many taps as the real noise region."""
    sim = _sim(scenario, seed, None)
    return np.abs(sim.noise_samples(frames, NOISE_TAPS))


def noise_stats(mag: np.ndarray) -> NoiseStats:
    rms = np.sqrt(np.mean(mag**2, axis=1, keepdims=True))
    x = mag - mag.mean(axis=1, keepdims=True)
    corr = np.sum(x[:, 1:] * x[:, :-1], axis=1) / np.sum(x * x, axis=1)
    return NoiseStats(len(mag), float(np.mean(mag.mean(axis=1, keepdims=True) / rms)), float(np.mean(mag > 3 * rms)),
                      float(corr.mean()))


def level_by_distance(scenario: Scenario | str = "office", frames: int = 100, seed: int = 0) -> dict[str, tuple[float, float]]:
    """Median line-of-sight peak (empty room) of each link of the simulator and its length:
    {link: (length m, peak)}. The links' hardware offsets act before the level control, which
    takes them out as the chip's does (the captures are one pair of radios at four distances)."""
    from pcc.simulator.config import parse_link

    sim = _sim(scenario, seed, None)
    rep = sim.reports(None, n_frames=frames)
    peak = np.where(rep.lost, np.nan, np.abs(rep.cir).max(axis=2))
    out = {}
    for li, link in enumerate(sim.links):
        tx, rx = (sim.scenario.node(i) for i in parse_link(link))
        out[link] = (float(np.hypot(tx.x - rx.x, tx.y - rx.y)), float(np.nanmedian(peak[:, li])))
    return out


def simulated_links(scenario: Scenario | str = "office", frames: int = 400, seed: int = 0,
                    liveliness: float | None = None) -> list[Windows]:
    """Empty-room windows of each link on its own (`frames` reports: 10 s at 40 Hz by default,
    long enough for the room's slow motions), at the scenario's or another liveliness level."""
    from pcc.simulator.mesh import MeshSimulator

    sim = MeshSimulator(load_scenario(scenario, liveliness=liveliness), load_person("P0"), seed=seed)
    rep = sim.reports(None, n_frames=frames)
    return [_windows(sim, rep, links=np.arange(len(sim.links))[None, :] == li) for li in range(len(sim.links))]


def tail_stats(w: Windows) -> TailStats:
    mag, fpt = w.mag.astype(float), w.first_path_tap
    noise_power = (NOISE_RMS_PER_STD_NOISE * w.std_noise.astype(float)) ** 2  # per frame
    noise = float(noise_power.mean())
    power = np.mean(mag**2, axis=0)
    excess = np.arange(mag.shape[1]) - fpt
    smooth = np.convolve(power, np.ones(5) / 5, mode="same")
    below = np.flatnonzero((excess >= 10) & (10 * np.log10(smooth / noise) < REACH_OVER_NOISE_DB))
    reach = float(excess[below[0]] if len(below) else excess[-1]) * TAP_PERIOD_NS
    a, b = TAIL_OVER_NOISE_TAPS
    over = float(10 * np.log10(power[fpt + a: fpt + b + 1].mean() / noise))
    sel = (excess >= -2) & (power >= 10 ** (REACH_OVER_NOISE_DB / 10) * noise)
    pdp, tau = np.maximum(power - noise, 0.0)[sel], excess[sel] * TAP_PERIOD_NS
    mean_tau = np.sum(pdp * tau) / np.sum(pdp)
    spread = float(np.sqrt(max(np.sum(pdp * tau**2) / np.sum(pdp) - mean_tau**2, 0.0)))
    k0, k1 = TAIL_FIT_TAPS
    fit = np.arange(fpt + k0, fpt + k1)
    rel = np.mean((mag / mag.max(axis=1, keepdims=True)) ** 2, axis=0)  # as `los_stats`
    slope = float(np.polyfit(fit * TAP_PERIOD_NS, 10 * np.log10(rel[fit]), 1)[0])

    def cv(x: np.ndarray) -> np.ndarray:  # std / mean over frames, the noise's variance taken out
        return np.sqrt(np.maximum(x.var(axis=0) - noise / 2, 0.0)) / x.mean(axis=0)

    strong = power >= 10 ** (STRONG_TAP_DB / 10) * noise
    return TailStats(
        n=len(mag), reach_ns=reach, over_noise_db=over, decay_db_per_ns=slope, delay_spread_ns=spread,
        strong_taps=int(strong.sum()), strong_tap_cv=float(np.median(cv(mag)[strong])),
        peak_cv=float(cv(mag.max(axis=1)[:, None])[0]),
    )


def spur_stats(mag: np.ndarray, first_tap: int = NOISE_TAPS[0], period: int = 63) -> SpurStats:
    """`mag` (N, T): noise-only magnitudes of accumulator taps first_tap .. first_tap + T."""
    rms = np.sqrt(np.mean(mag**2, axis=1, keepdims=True))
    per_tap = np.mean((mag / rms) ** 2, axis=0)
    taps = first_tap + np.arange(mag.shape[1])
    comb = per_tap[taps % period == 0].mean() / np.median(per_tap)
    beyond = mag > 3 * rms
    hits = beyond.sum(axis=0)
    often = hits >= max(2, int(np.ceil(0.03 * len(mag))))
    return SpurStats(float(10 * np.log10(comb)), float(hits[often].sum() / max(hits.sum(), 1)))


def los_stats(w: Windows) -> LosStats:
    mag, fpt = w.mag, w.first_path_tap
    peak = mag.max(axis=1)
    peak_idx = mag.argmax(axis=1)
    after = peak_idx - (fpt + w.fp_frac)
    rel = mag / peak[:, None]
    lobe = (rel[:, fpt - 2 : fpt + 9] >= 0.5).sum(axis=1)
    power = np.mean(rel**2, axis=0)
    k0, k1 = TAIL_FIT_TAPS
    taps = np.arange(fpt + k0, fpt + k1)
    slope = np.polyfit(taps * TAP_PERIOD_NS, 10 * np.log10(power[taps]), 1)[0]
    l0, l1 = TAIL_LEVEL_TAPS
    return LosStats(
        n=len(mag),
        peak_acc=float(peak.mean()),
        peak_after_fp_taps=float(after.mean()),
        peak_after_fp_std_taps=float(after.std()),
        main_lobe_taps=float(lobe.mean()),
        peak_to_noise_db=float(np.mean(20 * np.log10(peak / w.std_noise))),
        std_noise_acc=float(w.std_noise.mean()),
        tail_slope_db_per_ns=float(slope),
        tail_level_db=float(10 * np.log10(power[fpt + l0 : fpt + l1].mean())),
        rxpacc=float(w.rxpacc.mean()),
        shape=[float(v) for v in rel[:, fpt + SHAPE_OFFSETS].mean(axis=0)],
        lde_threshold_over_std=float(np.mean(w.lde_threshold / w.std_noise)) if w.lde_threshold is not None else float("nan"),
        lde_threshold_over_peak=float(np.mean(w.lde_threshold / peak)) if w.lde_threshold is not None else float("nan"),
        first_path_over_peak=float(rel[:, fpt + 1].mean()),
    )


def shape_rms(a: LosStats, b: LosStats) -> float:
    return float(np.sqrt(np.mean((np.array(a.shape) - np.array(b.shape)) ** 2)))


def comparison_table(real: LosStats, sim: LosStats) -> str:
    rows = [
        ("windows compared", f"{real.n}", f"{sim.n}"),
        ("peak magnitude (accumulator units)", f"{real.peak_acc:.0f}", f"{sim.peak_acc:.0f}"),
        ("peak after FP_INDEX/64 (taps), mean", f"{real.peak_after_fp_taps:.2f}", f"{sim.peak_after_fp_taps:.2f}"),
        ("peak after FP_INDEX/64 (taps), std", f"{real.peak_after_fp_std_taps:.2f}", f"{sim.peak_after_fp_std_taps:.2f}"),
        ("main lobe: taps >= half the peak", f"{real.main_lobe_taps:.2f}", f"{sim.main_lobe_taps:.2f}"),
        ("peak / STD_NOISE (dB)", f"{real.peak_to_noise_db:.1f}", f"{sim.peak_to_noise_db:.1f}"),
        ("STD_NOISE (accumulator units)", f"{real.std_noise_acc:.1f}", f"{sim.std_noise_acc:.1f}"),
        (f"tail decay, taps +{TAIL_FIT_TAPS[0]}..+{TAIL_FIT_TAPS[1]} (dB/ns)", f"{real.tail_slope_db_per_ns:.2f}",
         f"{sim.tail_slope_db_per_ns:.2f}"),
        (f"tail power, taps +{TAIL_LEVEL_TAPS[0]}..+{TAIL_LEVEL_TAPS[1]} (dB re peak)", f"{real.tail_level_db:.1f}",
         f"{sim.tail_level_db:.1f}"),
        ("RXPACC", f"{real.rxpacc:.1f}", f"{sim.rxpacc:.1f}"),
    ]
    lines = ["| statistic (line of sight) | real DW1000 | simulator |", "| --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    offs = " ".join(f"{o:+d}" for o in SHAPE_OFFSETS)
    lines.append(f"| mean shape, taps {offs} re peak | {' '.join(f'{v:.2f}' for v in real.shape)} | "
                 f"{' '.join(f'{v:.2f}' for v in sim.shape)} |")
    lines.append(f"| shape rms difference | | {shape_rms(real, sim):.3f} |")
    return "\n".join(lines)


def fit_pulse(n_eval: int = 900, rolloff: float = 0.5) -> dict:
    """Fit the pulse components, the detector's offset and its jitter to the real captures.

    The roll-off stays at the IEEE 802.15.4a reference pulse's: a root-raised-cosine of 2 ns at
    beta = 0.5, which after the receiver's matched filter is a raised cosine of beta = 0.5."""
    from scipy.optimize import minimize

    real = los_stats(load_real())
    target = np.array(real.shape)

    def radio_of(x):
        lead, jitter, *comps = x
        pulse = [{"delay_ns": 0.0, "amplitude": 1.0}]
        pulse += [{"delay_ns": float(d), "amplitude": float(a)} for d, a in zip(comps[::2], comps[1::2], strict=True)]
        return {
            "pulse_rolloff": rolloff,
            "lde_offset_taps": float(lead),
            "leading_edge_jitter_taps": float(abs(jitter)),
            "pulse": pulse,
        }

    def cost(x):
        from pcc.simulator.config import Radio

        upd = radio_of(x)
        upd["pulse"] = Radio.model_validate({"pulse": upd["pulse"]}).pulse
        s = los_stats(simulated(frames=40, radio_update=upd))
        return float(
            np.mean((np.array(s.shape) - target) ** 2)
            + 0.02 * (s.peak_after_fp_taps - real.peak_after_fp_taps) ** 2
            + 0.01 * (s.peak_after_fp_std_taps - real.peak_after_fp_std_taps) ** 2
            + 0.005 * (s.main_lobe_taps - real.main_lobe_taps) ** 2
        )

    # start: a flat-topped main lobe (two components 2 ns apart) and ringing after it
    x0 = np.array([0.64, 0.45, 2.0, 0.9, 4.1, 0.7, 6.1, 0.2])
    res = minimize(cost, x0, method="Nelder-Mead", options={"maxfev": n_eval, "xatol": 1e-3, "fatol": 1e-6})
    out = radio_of(res.x)
    out["cost"] = float(res.fun)
    return out


def _per_capture(folder: Path = REAL_DIR) -> list[tuple[str, LosStats, NoiseStats]]:
    out = []
    for name in (*LOS_FILES, *NLOS_FILES):
        w = load_real(folder, (name,))
        out.append((name.split("_")[0] + (" blocked" if "nlos" in name else ""), los_stats(w), noise_stats(w.noise)))
    return out


def full_table(folder: Path = REAL_DIR, seed: int = 0) -> str:
    """Every capture beside the simulator's line of sight (empty office) and blocked path (a person
    across the longest links): the table simulator/README.md quotes."""
    caps = _per_capture(folder)
    los_real = load_real(folder)
    real_all, real_noise = los_stats(los_real), noise_stats(los_real.noise)
    sim_los, sim_blk = los_stats(simulated(seed=seed)), los_stats(simulated_blocked(seed=seed))
    sim_noise = noise_stats(simulated_noise(seed=seed))
    levels = level_by_distance(seed=seed)
    cols = [(n, s_, z) for n, s_, z in caps[:3]] + [("LOS, all", real_all, real_noise), ("sim LOS", sim_los, sim_noise)]
    cols += [(caps[3][0], caps[3][1], caps[3][2]), ("sim blocked", sim_blk, sim_noise)]
    rows = [
        ("windows", lambda s, z: f"{s.n}"),
        ("peak (accumulator units)", lambda s, z: f"{s.peak_acc:.0f}"),
        ("STD_NOISE", lambda s, z: f"{s.std_noise_acc:.1f}"),
        ("peak / STD_NOISE (dB)", lambda s, z: f"{s.peak_to_noise_db:.1f}"),
        ("LDE threshold / STD_NOISE", lambda s, z: f"{s.lde_threshold_over_std:.1f}"),
        ("LDE threshold / peak", lambda s, z: f"{s.lde_threshold_over_peak:.3f}"),
        ("peak after FP_INDEX/64 (taps), mean", lambda s, z: f"{s.peak_after_fp_taps:.2f}"),
        ("peak after FP_INDEX/64 (taps), std", lambda s, z: f"{s.peak_after_fp_std_taps:.2f}"),
        ("tap floor(FP)+1 / peak", lambda s, z: f"{s.first_path_over_peak:.2f}"),
        ("main lobe: taps >= half the peak", lambda s, z: f"{s.main_lobe_taps:.2f}"),
        (f"tail decay, taps +{TAIL_FIT_TAPS[0]}..+{TAIL_FIT_TAPS[1]} (dB/ns)", lambda s, z: f"{s.tail_slope_db_per_ns:.2f}"),
        (f"tail power, taps +{TAIL_LEVEL_TAPS[0]}..+{TAIL_LEVEL_TAPS[1]} (dB re peak)", lambda s, z: f"{s.tail_level_db:.1f}"),
        ("RXPACC", lambda s, z: f"{s.rxpacc:.1f}"),
        ("noise: mean / rms of magnitude", lambda s, z: f"{z.mean_over_rms:.3f}"),
        ("noise: fraction beyond 3 x rms", lambda s, z: f"{z.beyond_3rms:.4f}"),
        ("noise: neighbour-tap magnitude correlation", lambda s, z: f"{z.neighbour_corr:.2f}"),
    ]
    lines = ["| statistic | " + " | ".join(c[0] for c in cols) + " |", "| --- |" + " --- |" * len(cols)]
    for label, fmt in rows:
        lines.append(f"| {label} | " + " | ".join(fmt(s_, z) for _, s_, z in cols) + " |")
    real_peaks = [s_.peak_acc for _, s_, _ in caps[:3]]
    sim_peaks = [p for _, p in levels.values()]
    lengths = [d for d, _ in levels.values()]
    lines.append("")
    lines.append(f"Line-of-sight peak over distance: real {min(real_peaks):.0f}-{max(real_peaks):.0f} at 2-8.41 m "
                 f"({20 * np.log10(max(real_peaks) / min(real_peaks)):.2f} dB apart, path loss 12.5 dB); simulator, "
                 f"median of each link, {min(sim_peaks):.0f}-{max(sim_peaks):.0f} over links of {min(lengths):.1f}-{max(lengths):.1f} m "
                 f"({20 * np.log10(max(sim_peaks) / min(sim_peaks)):.2f} dB apart, path loss "
                 f"{20 * np.log10(max(lengths) / min(lengths)):.1f} dB).")
    offs = " ".join(f"{o:+d}" for o in SHAPE_OFFSETS)
    lines.append("")
    lines.append(f"Mean line-of-sight shape, |CIR| / peak at taps {offs} from floor(FP_INDEX/64) "
                 f"(rms difference {shape_rms(real_all, sim_los):.3f}):")
    lines.append("")
    lines.append("| tap | " + " | ".join(f"{o:+d}" for o in SHAPE_OFFSETS) + " |")
    lines.append("| --- |" + " --- |" * len(SHAPE_OFFSETS))
    lines.append("| real | " + " | ".join(f"{v:.2f}" for v in real_all.shape) + " |")
    lines.append("| simulator | " + " | ".join(f"{v:.2f}" for v in sim_los.shape) + " |")
    lines.append("")
    lines.append(tail_table(folder, seed))
    return "\n".join(lines)


#: liveliness levels `tail_table` shows: a still room, the captures' line-of-sight level (the
#: office's default), the lively end
TABLE_LEVELS = ((0.0, "sim still (0)"), (None, "sim office"), (1.0, "sim lively (1)"))


def tail_table(folder: Path = REAL_DIR, seed: int = 0) -> str:
    """The multipath tail, the frame-to-frame variation and the spurs of every capture beside the
    simulator's 14 links at three liveliness levels (median and range over the links)."""
    caps = [(label, tail_stats(load_real(folder, (name,))), spur_stats(load_real(folder, (name,)).noise))
            for label, name in zip(("2m", "4.55m", "8.41m", "12.79m blocked"), (*LOS_FILES, *NLOS_FILES), strict=True)]
    default = load_scenario("office").liveliness.level
    sims = []
    for level, label in TABLE_LEVELS:
        links = [tail_stats(w) for w in simulated_links(seed=seed, liveliness=level)]
        sims.append((label.replace("office", f"office ({default:g})"), links))
    spurs = spur_stats(simulated_noise(seed=seed))
    rows = [
        ("tail reach above the noise (ns)", "reach_ns", "{:.0f}"),
        (f"tail over the noise, taps +{TAIL_OVER_NOISE_TAPS[0]}..+{TAIL_OVER_NOISE_TAPS[1]} (dB)", "over_noise_db", "{:.1f}"),
        (f"tail decay, taps +{TAIL_FIT_TAPS[0]}..+{TAIL_FIT_TAPS[1]} (dB/ns)", "decay_db_per_ns", "{:.2f}"),
        ("rms delay spread (ns)", "delay_spread_ns", "{:.1f}"),
        (f"strong taps (>= {STRONG_TAP_DB:g} dB over the noise)", "strong_taps", "{:.0f}"),
        ("strong-tap variation, std / mean", "strong_tap_cv", "{:.2f}"),
        ("peak variation, std / mean (%)", "peak_cv", "{:.1f}"),
    ]
    head = [c[0] for c in caps] + [label for label, _ in sims]
    lines = ["| statistic | " + " | ".join(head) + " |", "| --- |" + " --- |" * len(head)]
    for label, attr, fmt in rows:
        scale = 100.0 if attr == "peak_cv" else 1.0
        real = [fmt.format(scale * getattr(t, attr)) for _, t, _ in caps]
        sim = []
        for _, links in sims:
            v = scale * np.array([getattr(t, attr) for t in links], dtype=float)
            sim.append(f"{fmt.format(np.median(v))} ({fmt.format(v.min())} .. {fmt.format(v.max())})")
        lines.append(f"| {label} | " + " | ".join(real + sim) + " |")
    spur = [f"{z.comb_over_noise_db:.1f} dB, {z.repeat_share:.2f}" for _, _, z in caps]
    spur += [f"{spurs.comb_over_noise_db:.1f} dB, {spurs.repeat_share:.2f}"] * len(sims)
    lines.append("| spurs: taps 63 k over the median tap, share of > 3 rms taps on recurring taps | " + " | ".join(spur) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if argv[:1] == ["fit-pulse"]:
        print(fit_pulse())
        return 0
    print(full_table())
    if "--json" in argv:
        import json

        real = los_stats(load_real())
        sim = los_stats(simulated())
        print(json.dumps({"real": asdict(real), "simulator": asdict(sim)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
