"""A lively empty room: the small motions a real room has when nobody is walking in it.

Real empty rooms are not still. In one furnished room the strong taps of a DW1000 window vary
frame to frame by a std/mean of 0.19-0.35 and the peak by 6-11 %; the project's own line-of-sight
captures show 0.19-0.26 and 1-2.3 %, the blocked one 0.35 and 5.9 % (`python -m
pcc.simulator.calibration`). Three things make a room lively here, all scaled by one `level`
(0 still, 1 the lively end; `Liveliness` in the scenario file):

* movers: named point scatterers that move a little by themselves, rendered per frame with the
  bistatic radar equation as the body's echo: a curtain or a plant swaying (an Ornstein-Uhlenbeck
  displacement), a fan's blade (a point on a circle), a person breathing behind a wall (a
  sinusoidal chest displacement, seen through the wall's two-way loss). `level` scales every
  displacement: at level 0 they stand still and are static scatterers like any other;
* the moving share of the diffuse tail (`diffuse.py`): whatever nobody named (papers, leaves,
  cables, people in the next rooms) moves part of the reverberant field; that share is a complex
  Gaussian process per link and tap of excess delay, of the tail's power profile, correlated over
  `dynamic_tau_s` (the tapped-delay-line fading model), band-limited by the received pulse;
* the receiver's gain steps: the level control works in steps; near a step boundary it toggles
  (a random telegraph per link, `gain_step_rate_hz`), so the window's level jumps by
  `gain_step_db` x level^2 (a calm room's level control hardly toggles). A network that
  normalises each report never sees it; the raw peak does.

Each process keeps its state across calls and draws from its own random stream (the recording's
seed and `Liveliness.seed`), so a walk's other random numbers do not depend on the level.
"""

from __future__ import annotations

import numpy as np

from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.simulator.config import Mover, Scenario
from pcc.simulator.constants import SPEED_OF_LIGHT_MPS, TAP_PERIOD_NS
from pcc.simulator.diffuse import power_density_per_ns
from pcc.simulator.pulse import Pulse


class MoverMotion:
    """One mover's position over time: `positions(t_s)` (F, 3), continuous across calls."""

    def __init__(self, mover: Mover, level: float, rng: np.random.Generator, rate_hz: float) -> None:
        self.mover, self.level, self.rate_hz = mover, float(level), float(rate_hz)
        a = np.radians(mover.direction_deg)
        self.u = np.array([np.cos(a), np.sin(a), 0.0])
        self.centre = np.array([mover.x, mover.y, mover.z])
        self._rng = rng
        self._phase = float(rng.uniform(0, 2 * np.pi))
        self._ou = float(rng.standard_normal())

    def positions(self, t_s: np.ndarray) -> np.ndarray:
        m, t = self.mover, np.asarray(t_s, dtype=float)
        scale = self.level * m.displacement_m
        if m.kind == "breathing":
            offset = scale * np.sin(2 * np.pi * t / m.period_s + self._phase)
            return self.centre[None] + offset[:, None] * self.u[None]
        if m.kind == "rotor":  # a blade's tip on a circle in the plane of `direction` and the vertical
            w = 2 * np.pi * t / m.period_s + self._phase
            return self.centre[None] + scale * (np.cos(w)[:, None] * self.u[None] + np.sin(w)[:, None] * np.array([0, 0, 1.0]))
        # sway: an Ornstein-Uhlenbeck displacement of standard deviation `scale`, correlation period_s
        rho = np.exp(-1.0 / (self.rate_hz * m.period_s))
        w = self._rng.standard_normal(len(t)) * np.sqrt(1 - rho**2)
        x = np.empty(len(t))
        state = self._ou
        for i in range(len(t)):  # a short loop per block; a frame's sway depends on the one before
            state = rho * state + w[i]
            x[i] = state
        self._ou = state
        return self.centre[None] + (scale * x)[:, None] * self.u[None]


class RoomLiveliness:
    """The lively room's per-frame part for one simulator: movers' paths, the moving diffuse share
    (rendered into wide windows), and each link's gain steps."""

    def __init__(self, scenario: Scenario, pairs: list[tuple[int, int]], los_delay_ns: np.ndarray, pulse: Pulse,
                 wide_taps: int, margin_before_taps: int, seed: int, rate_hz: float = SUPERFRAME_RATE_HZ) -> None:
        live = scenario.liveliness
        self.level = float(live.level)
        self.rate_hz = float(rate_hz)
        self.pulse = pulse
        self.wide_taps, self.margin = int(wide_taps), int(margin_before_taps)
        self.los_delay_ns = np.asarray(los_delay_ns, dtype=float)
        self.carrier_hz = scenario.radio.carrier_hz
        self.wavelength_m = SPEED_OF_LIGHT_MPS / self.carrier_hz
        self._rng = np.random.default_rng([int(seed), int(live.seed), 0x1A1E])
        self.motions = [MoverMotion(m, self.level, self._rng, rate_hz) for m in live.movers]
        self.tx = np.array([[scenario.node(a).x, scenario.node(a).y, scenario.node(a).z] for a, _ in pairs])
        self.rx = np.array([[scenario.node(b).x, scenario.node(b).y, scenario.node(b).z] for _, b in pairs])
        L = len(pairs)
        # the moving share of the tail: per link, one bin per tap of excess delay
        share = live.dynamic_share * self.level
        self.bins = wide_taps
        excess_ns = np.arange(self.bins) * TAP_PERIOD_NS
        power = np.array([power_density_per_ns(scenario, los + excess_ns, los) for los in self.los_delay_ns]) * TAP_PERIOD_NS
        self.dynamic_amp = np.sqrt(share * power)  # (L, bins)
        self.has_dynamic = bool(share > 0 and np.any(power > 0))
        self.static_diffuse_factor = float(np.sqrt(max(1.0 - share, 0.0)))
        self._rho = float(np.exp(-1.0 / (self.rate_hz * live.dynamic_tau_s)))
        # one process per pair of nodes: the channel is reciprocal, 0-1 and 1-0 see the same motions
        unordered = [tuple(sorted(p)) for p in pairs]
        unique = sorted(set(unordered))
        self._pair_index = np.array([unique.index(p) for p in unordered])
        U = len(unique)
        self._z = (self._rng.standard_normal((U, self.bins)) + 1j * self._rng.standard_normal((U, self.bins))) / np.sqrt(2)
        # gain steps: a telegraph per link between 0 and step_db
        self.step_db = live.gain_step_db * self.level**2  # a still room's level control hardly toggles
        self._p_toggle = 1.0 - np.exp(-live.gain_step_rate_hz / self.rate_hz) if self.step_db > 0 else 0.0
        self._step_state = self._rng.uniform(size=L) < 0.5

    @property
    def active(self) -> bool:
        """Anything to render per frame (movers stand in the room even when still)."""
        return bool(self.motions) or self.has_dynamic

    def mover_paths(self, t_s: np.ndarray, o: np.ndarray, out: list) -> None:
        """Append (row, window position, amplitude) of every mover on every link for frames t_s,
        o (n, L) the line of sight's window position."""
        n, L = o.shape
        for motion in self.motions:
            m = motion.mover
            s = motion.positions(t_s)  # (n, 3)
            d1 = np.linalg.norm(s[:, None, :] - self.tx[None], axis=2)
            d2 = np.linalg.norm(self.rx[None] - s[:, None, :], axis=2)
            delay_ns = (d1 + d2) / SPEED_OF_LIGHT_MPS * 1e9
            amp = (-np.sqrt(m.rcs_m2) * 10 ** (-m.wall_loss_db / 20) * self.wavelength_m / ((4 * np.pi) ** 1.5 * d1 * d2)
                   * np.exp(-2j * np.pi * self.carrier_hz * delay_ns * 1e-9))
            excess = (delay_ns - self.los_delay_ns[None, :]) / TAP_PERIOD_NS
            out.append((np.arange(n * L), (o + self.margin + excess).ravel(), amp.ravel()))

    def dynamic_windows(self, o: np.ndarray) -> np.ndarray:
        """(n, L, wide_taps) complex64: the moving share of the tail in the wide windows of n
        consecutive frames (advances the process by n frames)."""
        n, L = o.shape
        U = self._z.shape[0]
        z = np.empty((n, U, self.bins), dtype=np.complex128)
        w = (self._rng.standard_normal((n, U, self.bins)) + 1j * self._rng.standard_normal((n, U, self.bins))) / np.sqrt(2)
        c = np.sqrt(1 - self._rho**2)
        state = self._z
        for i in range(n):
            state = self._rho * state + c * w[i]
            z[i] = state
        self._z = state
        x = z[:, self._pair_index] * self.dynamic_amp[None]
        # every bin of a frame sits at o + margin + j: one convolution with the pulse sampled at frac(o)
        q, lo, hi = Pulse.STEPS_PER_TAP, self.pulse.lo_taps, self.pulse.hi_taps
        base = np.floor(o)
        frac_idx = np.rint((o - base) * q).astype(np.intp)
        kernel = self.pulse.table[frac_idx]  # (n, L, span): p(m - frac) for m = lo..hi
        span = hi - lo + 1
        n_fft = 1 << int(np.ceil(np.log2(self.bins + span - 1)))
        full = np.fft.ifft(np.fft.fft(x, n_fft, axis=2) * np.fft.fft(kernel, n_fft, axis=2), axis=2)
        # full[i] is at window tap base + margin + lo + i
        k = np.arange(self.wide_taps)[None, None, :] - (base.astype(np.intp) + self.margin + lo)[..., None]
        ok = (k >= 0) & (k < n_fft)
        out = np.take_along_axis(full, np.clip(k, 0, n_fft - 1), axis=2)
        return np.where(ok, out, 0).astype(np.complex64)

    def gain_steps_db(self, n: int) -> np.ndarray:
        """(n, L) dB: each link's gain step at n consecutive frames."""
        L = len(self._step_state)
        if self._p_toggle == 0 or n == 0:
            return np.zeros((n, L))
        flips = self._rng.uniform(size=(n, L)) < self._p_toggle
        state = self._step_state[None, :] ^ (np.cumsum(flips, axis=0) % 2 == 1)
        self._step_state = state[-1].copy()
        return np.where(state, self.step_db, 0.0)
