"""Static propagation paths of one link: line of sight, image sources to order 2, point scatterers.

A path is a polyline from the transmitter to the receiver; its delay is its length / c and its
complex amplitude is the free-space factor lambda / (4 pi d) times the reflection coefficients and
the carrier phase exp(-j 2 pi f_c tau). The polyline's straight segments are kept because the
person shadows a path wherever it crosses one of them (`pcc.simulator.person`).

The room is a box [0, Lx] x [0, Ly] x [0, Lz]; the six planes are numbered
0 x_min, 1 x_max, 2 y_min, 3 y_max, 4 floor, 5 ceiling.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from pcc.simulator.config import Scenario
from pcc.simulator.constants import SPEED_OF_LIGHT_MPS, TAP_PERIOD_NS, WINDOW_TAPS
from pcc.simulator.diffuse import diffuse_components

PLANE_NAMES = ("x_min", "x_max", "y_min", "y_max", "floor", "ceiling")
PLANE_AXIS = (0, 0, 1, 1, 2, 2)


def plane_values(scenario: Scenario) -> tuple[float, ...]:
    sx, sy, sz = scenario.room.size_m
    return (0.0, sx, 0.0, sy, 0.0, sz)


def plane_reflections(scenario: Scenario) -> np.ndarray:
    r = scenario.room.reflection
    return np.array([r.x_min, r.x_max, r.y_min, r.y_max, r.floor, r.ceiling])


def plane_roughness(scenario: Scenario) -> np.ndarray:
    r = scenario.room.roughness_m
    return np.array([r.x_min, r.x_max, r.y_min, r.y_max, r.floor, r.ceiling])


def roughness_factor(height_std_m: np.ndarray | float, cos_incidence: np.ndarray | float, wavelength_m: float) -> np.ndarray:
    """Rayleigh roughness factor of a specular reflection, exp(-8 (pi h cos(theta_i) / lambda)^2)
    (Beckmann and Spizzichino 1963; used for indoor walls by Landron, Feuerstein and Rappaport,
    IEEE TAP 44(3), 1996): a rough surface scatters part of the energy out of the specular path,
    most at normal incidence, little at grazing incidence."""
    g = np.pi * np.asarray(height_std_m) * np.asarray(cos_incidence) / wavelength_m
    return np.exp(-8.0 * g**2)


def mirror(points: np.ndarray, plane: int, scenario: Scenario) -> np.ndarray:
    """Mirror image(s) of points (..., 3) in one plane of the room."""
    out = np.array(points, dtype=float, copy=True)
    axis = PLANE_AXIS[plane]
    out[..., axis] = 2.0 * plane_values(scenario)[plane] - out[..., axis]
    return out


@dataclass
class PathSet:
    """Propagation paths of one link.

    delay_ns (P,), amplitude (P,) complex128 (free space x reflections x carrier phase),
    kind (P,) labels; segments: seg_start (S, 3), seg_end (S, 3), seg_path (S,) index of the path.
    """

    delay_ns: np.ndarray
    amplitude: np.ndarray
    kind: list[str]
    seg_start: np.ndarray
    seg_end: np.ndarray
    seg_path: np.ndarray

    def __len__(self) -> int:
        return len(self.delay_ns)

    def index(self, kind: str) -> int:
        return self.kind.index(kind)


def _reflection_points(tx: np.ndarray, rx: np.ndarray, planes: tuple[int, ...], scenario: Scenario):
    """Reflection points of the specular path tx -> planes... -> rx, or None when it is not valid."""
    values = plane_values(scenario)
    images = [tx]
    for p in planes:
        images.append(mirror(images[-1], p, scenario))
    points = []
    target = rx
    # Walk back from the receiver: the ray towards the last image crosses the last plane first.
    for k in range(len(planes) - 1, -1, -1):
        plane = planes[k]
        axis = PLANE_AXIS[plane]
        src = images[k + 1]
        denom = src[axis] - target[axis]
        if abs(denom) < 1e-12:
            return None
        s = (values[plane] - target[axis]) / denom
        if not (1e-9 < s < 1 - 1e-9):
            return None
        q = target + s * (src - target)
        size = scenario.room.size_m
        if np.any(q < -1e-9) or np.any(q > np.asarray(size) + 1e-9):
            return None
        points.append(q)
        target = q
    return points[::-1], float(np.linalg.norm(images[-1] - rx))


def static_paths(scenario: Scenario, tx_id: int, rx_id: int, *, max_excess_taps: float | None = None) -> PathSet:
    """Every static path of link tx -> rx whose excess delay fits the reported window: specular
    (polylines the body can shadow), then the diffuse tail's components (kind `diffuse:k`)."""
    radio = scenario.radio
    wavelength_m = SPEED_OF_LIGHT_MPS / radio.carrier_hz
    tx_node, rx_node = scenario.node(tx_id), scenario.node(rx_id)
    tx = np.array([tx_node.x, tx_node.y, tx_node.z])
    rx = np.array([rx_node.x, rx_node.y, rx_node.z])
    if max_excess_taps is None:
        max_excess_taps = WINDOW_TAPS + 12
    gammas = plane_reflections(scenario)
    rough = plane_roughness(scenario)

    polylines: list[list[np.ndarray]] = []
    gains: list[complex] = []
    kinds: list[str] = []
    lengths: list[float] = []

    def add(points: list[np.ndarray], factor: complex, kind: str, length_m: float | None = None) -> None:
        if length_m is None:
            length_m = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(points)))
        polylines.append(points)
        gains.append(factor)
        kinds.append(kind)
        lengths.append(length_m)

    def radar_factor(s: np.ndarray, rcs_m2: float) -> float:
        """Bistatic radar equation relative to the free-space factor lambda / (4 pi d) of the path:
        lambda sqrt(sigma) / ((4 pi)^1.5 d1 d2) = [lambda / (4 pi d)] x sqrt(sigma) d / (sqrt(4 pi) d1 d2)."""
        d1, d2 = np.linalg.norm(s - tx), np.linalg.norm(rx - s)
        return float(np.sqrt(rcs_m2) * (d1 + d2) / (np.sqrt(4 * np.pi) * d1 * d2))

    add([tx, rx], 1.0, "los")
    for order in range(1, scenario.room.max_order + 1):
        for planes in itertools.product(range(6), repeat=order):
            if any(a == b for a, b in itertools.pairwise(planes)):
                continue
            found = _reflection_points(tx, rx, planes, scenario)
            if found is None:
                continue
            points, length_m = found
            # Normal-incidence Fresnel coefficient of a denser medium: negative real; times the
            # roughness factor at each bounce's angle of incidence
            factor = np.prod([-gammas[p] for p in planes])
            chain = [tx, *points, rx]
            for k, p in enumerate(planes):
                d = chain[k + 1] - chain[k]
                factor *= float(roughness_factor(rough[p], abs(d[PLANE_AXIS[p]]) / np.linalg.norm(d), wavelength_m))
            if factor == 0:
                continue
            add([tx, *points, rx], complex(factor), "wall:" + "+".join(PLANE_NAMES[p] for p in planes), length_m)
    for sc in scenario.scatterers:
        s = np.array([sc.x, sc.y, sc.z])
        add([tx, s, rx], -radar_factor(s, sc.rcs_m2), f"scatterer:{sc.name}")
    for k, (s, rcs, phase) in enumerate(zip(*clutter_points(scenario), strict=True)):
        add([tx, s, rx], radar_factor(s, rcs) * np.exp(1j * phase), f"clutter:{k}")

    lengths_m = np.array(lengths)
    delay_ns = lengths_m / SPEED_OF_LIGHT_MPS * 1e9
    keep = (delay_ns - delay_ns[0]) / TAP_PERIOD_NS <= max_excess_taps
    idx = np.flatnonzero(keep)
    amplitude = (
        np.array(gains)[idx]
        * wavelength_m
        / (4 * np.pi * lengths_m[idx])
        * np.exp(-2j * np.pi * radio.carrier_hz * delay_ns[idx] * 1e-9)
    )
    # the diffuse tail (no polyline: a body takes a negligible share of the reverberant field)
    d_delay, d_amp = diffuse_components(scenario, tx_id, rx_id, float(delay_ns[0]), max_excess_taps * TAP_PERIOD_NS)
    kind_list = [kinds[i] for i in idx] + [f"diffuse:{k}" for k in range(len(d_delay))]
    seg_start, seg_end, seg_path = [], [], []
    for new, old in enumerate(idx):
        pts = polylines[old]
        for a, b in itertools.pairwise(pts):
            seg_start.append(a)
            seg_end.append(b)
            seg_path.append(new)
    return PathSet(
        delay_ns=np.concatenate([delay_ns[idx], d_delay]),
        amplitude=np.concatenate([amplitude, d_amp]),
        kind=kind_list,
        seg_start=np.array(seg_start),
        seg_end=np.array(seg_end),
        seg_path=np.array(seg_path, dtype=np.int64),
    )


def clutter_points(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (K, 3), radar cross-sections (K,, m^2) and phases (K,) of the seeded clutter."""
    cl = scenario.clutter
    rng = np.random.default_rng([cl.seed, 0xC1])
    sx, sy, _ = scenario.room.size_m
    (x0, x1), (y0, y1) = scenario.zone.x_m, scenario.zone.y_m
    m = cl.zone_margin_m
    nodes = np.array([[n.x, n.y, n.z] for n in scenario.nodes])
    points = []
    while len(points) < cl.count:
        p = np.array([rng.uniform(0.1, sx - 0.1), rng.uniform(0.1, sy - 0.1), rng.uniform(*cl.z_range_m)])
        if x0 - m < p[0] < x1 + m and y0 - m < p[1] < y1 + m:
            continue
        if min(np.linalg.norm(p - nodes, axis=1)) < cl.node_clearance_m:
            continue  # nothing sits on an antenna: a scatterer there would dwarf the direct path
        points.append(p)
    pts = np.array(points).reshape(-1, 3)
    if cl.jitter_m > 0:  # a session's day-to-day displacement, from its own stream: the room stays the room
        jitter = np.random.default_rng([cl.jitter_seed, 0x1177]).normal(0.0, cl.jitter_m, size=pts.shape)
        pts = np.clip(pts + jitter, 0.05, np.asarray(scenario.room.size_m) - 0.05)
    lo, hi = cl.rcs_range_m2
    rcs = np.exp(rng.uniform(np.log(lo), np.log(hi), size=cl.count))  # log-uniform
    phase = rng.uniform(0, 2 * np.pi, size=cl.count)
    return pts, rcs, phase
