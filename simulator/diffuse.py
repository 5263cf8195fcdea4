"""The room's diffuse multipath: the reverberant tail that walls and furniture scatter.

The image sources of `geometry.py` give the specular paths to order 2 and the point scatterers a
few more; a real room also scatters diffusely off every rough wall, shelf and chair, and bounces
beyond order 2 keep arriving until the room's absorption has eaten them. Together they form a
tail that decays exponentially and is nearly the same power on every link of a room (room
electromagnetics: Andersen, Nielsen, Pedersen, Bauch, Herdin, "Room electromagnetics", IEEE
Antennas Propag. Mag. 49(2), 2007; Steinboeck, Pedersen, Fleury, Wang, Raulefs, "Distance
dependent model for the delay power spectrum of in-room radio channels", IEEE TAP 61(1), 2013):

    P(tau) = G0 exp(-tau / T)  for tau after the direct path,  T = 4 V / (c A eta)  (Sabine)
    G0 = c lambda^2 / (8 pi V)  (isotropic antennas, one polarisation of a diffuse field)

with V the room's volume, A its surface and eta the mean absorption coefficient; tau counts from
the transmission, so a longer link sees a weaker tail, and a stronger one relative to its direct
path. One fixed realisation per link: components at random delays (`density_per_ns`) with complex
Gaussian amplitudes of that power, seeded by the unordered node pair (reciprocal). A day's clutter
jitter moves the furniture's share of them by centimetres, which redraws their carrier phases.
The tail rises over `rise_ns` after the direct path (the early part is the specular paths').
"""

from __future__ import annotations

import zlib

import numpy as np

from pcc.simulator.config import Scenario
from pcc.simulator.constants import SPEED_OF_LIGHT_MPS


def reverberation_time_ns(scenario: Scenario) -> float:
    """Sabine's T = 4 V / (c A eta) of the room, ns (inf when nothing absorbs)."""
    sx, sy, sz = scenario.room.size_m
    volume, area = sx * sy * sz, 2.0 * (sx * sy + sx * sz + sy * sz)
    eta = scenario.diffuse.absorption
    return float("inf") if eta <= 0 else 4.0 * volume / (SPEED_OF_LIGHT_MPS * area * eta) * 1e9


def power_density_per_ns(scenario: Scenario, delay_ns: np.ndarray, los_delay_ns: float) -> np.ndarray:
    """P(tau) of the tail relative to a unit transmitted impulse, per ns of delay (0 before the
    direct path, and everywhere when the scenario has no diffuse tail: absorption 0)."""
    d = scenario.diffuse
    tau = np.asarray(delay_ns, dtype=float)
    if d.absorption <= 0:
        return np.zeros_like(tau)
    sx, sy, sz = scenario.room.size_m
    wavelength_m = SPEED_OF_LIGHT_MPS / scenario.radio.carrier_hz
    g0_per_ns = SPEED_OF_LIGHT_MPS * wavelength_m**2 / (8 * np.pi * sx * sy * sz) * 1e-9
    excess = np.maximum(tau - los_delay_ns, 0.0)
    rise = 1.0 - np.exp(-excess / d.rise_ns) if d.rise_ns > 0 else np.ones_like(excess)
    return np.where(tau >= los_delay_ns, g0_per_ns * 10 ** (d.level_db / 10) * np.exp(-tau / reverberation_time_ns(scenario))
                    * rise, 0.0)


def diffuse_components(scenario: Scenario, tx_id: int, rx_id: int, los_delay_ns: float,
                       max_excess_ns: float) -> tuple[np.ndarray, np.ndarray]:
    """(delay_ns (M,), amplitude (M,) complex) of link tx -> rx's diffuse tail up to
    `max_excess_ns` after its direct path; empty without a diffuse tail."""
    d = scenario.diffuse
    if d.absorption <= 0 or max_excess_ns <= 0:
        return np.zeros(0), np.zeros(0, complex)
    pair = zlib.crc32(f"{min(tx_id, rx_id)}-{max(tx_id, rx_id)}".encode())
    rng = np.random.default_rng([d.seed, pair, 0xD1F])
    m = int(np.ceil(d.density_per_ns * max_excess_ns))
    delay = los_delay_ns + np.sort(rng.uniform(0.0, max_excess_ns, size=m))
    power = power_density_per_ns(scenario, delay, los_delay_ns) / d.density_per_ns
    amp = np.sqrt(power / 2) * (rng.standard_normal(m) + 1j * rng.standard_normal(m))
    furniture = rng.uniform(size=m) < d.furniture_share
    jitter = scenario.clutter.jitter_m
    if jitter > 0 and furniture.any():  # the day moved the furniture: those path lengths change by cm
        moved = np.random.default_rng([scenario.clutter.jitter_seed, pair, 0xD1F]).normal(0.0, 2 * jitter, size=m)
        amp = np.where(furniture, amp * np.exp(-2j * np.pi * scenario.radio.carrier_hz * moved / SPEED_OF_LIGHT_MPS), amp)
    return delay, amp
