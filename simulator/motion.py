"""How the person walks, and what a foot-mounted PDR makes of it.

The walker steers towards random waypoints inside the zone with a limited turn rate, slows down
for sharp turns, pauses now and then, and changes speed smoothly (acceleration-limited), so the
path never jumps. Its gait phase advances at stride frequency = speed / stride length, which the
foot-PDR model and the foot-IMU simulator (`pcc.simulator.foot_imu`) both follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.errors import UserError
from pcc.simulator.config import Person, Zone

#: the waypoints keep this far from the zone's edge; the walker itself never leaves the zone
_WAYPOINT_MARGIN_M = 0.2
_WAYPOINT_REACHED_M = 0.35
#: waypoints favour the edges (Beta(a, a) per axis, a < 1): paths between uniform waypoints
#: would crowd the middle of the zone and leave its border, where the test positions also are, bare
_WAYPOINT_BETA = 0.6
_EDGE_SLOWDOWN_M = 1.0
_LOOKAHEAD_M = 0.5
_EDGE_GAIN_HZ = 2.0
_MIN_WAYPOINT_DISTANCE_M = 1.5
_SPEED_TAU_S = 4.0
_WANDER_TAU_S = 1.5


@dataclass
class Walk:
    """A stretch of walk, one row per superframe.

    t_s: seconds since the walk began; position, velocity: body centre (m, m/s), true;
    speed_mps, heading_rad: the same in polar form (heading: direction of travel, from +x);
    gait_phase: phase of the IMU foot's gait cycle in [0, 1), 0 = its heel strike;
    stance: that foot is on the ground; heel_strike: a new cycle began at this frame;
    stride_length_m: the current stride (two steps); paused: the person stands still.
    """

    t_s: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    gait_phase: np.ndarray
    stance: np.ndarray
    heel_strike: np.ndarray
    stride_length_m: np.ndarray
    paused: np.ndarray
    rate_hz: float = SUPERFRAME_RATE_HZ
    stance_fraction: float = 0.6

    def __len__(self) -> int:
        return len(self.t_s)

    def __getitem__(self, sel) -> Walk:
        names = ["t_s", "position", "velocity", "speed_mps", "heading_rad", "gait_phase", "stance",
                 "heel_strike", "stride_length_m", "paused"]
        return Walk(**{n: getattr(self, n)[sel] for n in names}, rate_hz=self.rate_hz,
                    stance_fraction=self.stance_fraction)

    @classmethod
    def concatenate(cls, walks: list[Walk]) -> Walk:
        names = ["t_s", "position", "velocity", "speed_mps", "heading_rad", "gait_phase", "stance",
                 "heel_strike", "stride_length_m", "paused"]
        return Walk(**{n: np.concatenate([getattr(w, n) for w in walks]) for n in names},
                    rate_hz=walks[0].rate_hz, stance_fraction=walks[0].stance_fraction)

    @classmethod
    def standing(cls, xy: tuple[float, float], n: int = 1, heading_rad: float = 0.0, rate_hz: float = SUPERFRAME_RATE_HZ) -> Walk:
        """A person standing still at xy for n frames (for tests and empty-room comparisons)."""
        z = np.zeros(n)
        return cls(
            t_s=np.arange(n) / rate_hz,
            position=np.tile(np.asarray(xy, dtype=float), (n, 1)),
            velocity=np.zeros((n, 2)),
            speed_mps=z.copy(),
            heading_rad=np.full(n, heading_rad),
            gait_phase=z.copy(),
            stance=np.ones(n, dtype=bool),
            heel_strike=np.zeros(n, dtype=bool),
            stride_length_m=z.copy(),
            paused=np.ones(n, dtype=bool),
            rate_hz=rate_hz,
        )


@dataclass
class _WalkerState:
    position: np.ndarray
    heading_rad: float
    speed_mps: float
    waypoint: np.ndarray
    speed_factor: float = 1.0
    wander_rate_rad_s: float = 0.0
    pause_left_s: float = 0.0
    gait_phase: float = 0.0
    frame: int = 0


class Walker:
    """An endless, smooth, seeded random walk inside the zone; `next(n)` continues it."""

    def __init__(self, zone: Zone, person: Person, *, rate_hz: float = SUPERFRAME_RATE_HZ, seed: int = 0, stream: int = 0) -> None:
        """`stream` > 0 gives another walker of the same seed (the other people in the room)."""
        self.zone = zone
        self.gait = person.gait
        self.rate_hz = float(rate_hz)
        self.rng = np.random.default_rng([seed, 0x3A1] if stream == 0 else [seed, 0x3A1, int(stream)])
        lo, hi = self._bounds(_WAYPOINT_MARGIN_M)
        start = self.rng.uniform(lo, hi)
        self._buffer = np.zeros((0, 4))
        self.state = _WalkerState(
            position=start,
            heading_rad=float(self.rng.uniform(-np.pi, np.pi)),
            speed_mps=0.0,
            waypoint=self._new_waypoint(start),
            gait_phase=float(self.rng.uniform(0, 1)),
        )

    def _bounds(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([self.zone.x_m[0], self.zone.y_m[0]]) + margin
        hi = np.array([self.zone.x_m[1], self.zone.y_m[1]]) - margin
        return lo, hi

    def _new_waypoint(self, pos: np.ndarray) -> np.ndarray:
        lo, hi = self._bounds(_WAYPOINT_MARGIN_M)
        for _ in range(50):
            wp = lo + (hi - lo) * self.rng.beta(_WAYPOINT_BETA, _WAYPOINT_BETA, size=2)
            if np.linalg.norm(wp - pos) >= _MIN_WAYPOINT_DISTANCE_M:
                return wp
        return wp

    def _draws(self, n: int) -> np.ndarray:
        """n rows of (normal, normal, uniform, uniform), from fixed-size blocks, so that the walk
        does not depend on how it is cut into `next` calls."""
        while len(self._buffer) < n:
            block = np.concatenate([self.rng.standard_normal((4096, 2)), self.rng.uniform(size=(4096, 2))], axis=1)
            self._buffer = np.concatenate([self._buffer, block])
        out, self._buffer = self._buffer[:n], self._buffer[n:]
        return out

    def next(self, n_frames: int) -> Walk:
        g, st = self.gait, self.state
        dt = 1.0 / self.rate_hz
        n = int(n_frames)
        out = {k: np.zeros(n) for k in ("t", "x", "y", "vx", "vy", "v", "h", "ph", "sl")}
        stance = np.zeros(n, dtype=bool)
        strike = np.zeros(n, dtype=bool)
        paused = np.zeros(n, dtype=bool)
        (x_lo, y_lo), (x_hi, y_hi) = (tuple(map(float, b)) for b in self._bounds(0.0))
        max_turn = math.radians(g.max_turn_rate_dps)
        wander_sigma = math.radians(g.heading_wander_dps)
        rho = math.exp(-dt / _SPEED_TAU_S)
        rho_w = math.exp(-dt / _WANDER_TAU_S)
        speed_kick = g.speed_variability * math.sqrt(1 - rho**2)
        wander_kick = wander_sigma * math.sqrt(1 - rho_w**2)
        dv_max = g.max_accel_mps2 * dt
        pause_p = g.pause_rate_hz * dt
        p_lo, p_hi = g.pause_duration_s
        draws = self._draws(n).tolist()
        x, y = float(st.position[0]), float(st.position[1])
        wx, wy = float(st.waypoint[0]), float(st.waypoint[1])
        two_pi = 2 * math.pi
        cx, cy = 0.5 * (x_lo + x_hi), 0.5 * (y_lo + y_hi)
        for i in range(n):
            n0, n1, u0, u1 = draws[i]
            # speed: an Ornstein-Uhlenbeck factor around the preferred speed, zero while pausing
            st.speed_factor = 1.0 + (st.speed_factor - 1.0) * rho + speed_kick * n0
            if st.pause_left_s <= 0 and u0 < pause_p:
                st.pause_left_s = p_lo + u1 * (p_hi - p_lo)
            if math.hypot(wx - x, wy - y) < _WAYPOINT_REACHED_M:
                wx, wy = map(float, self._new_waypoint(np.array([x, y])))
            err = (math.atan2(wy - y, wx - x) - st.heading_rad + math.pi) % two_pi - math.pi
            # a wall ahead (the zone's edge within look-ahead): turn towards the middle instead
            ax = x + _LOOKAHEAD_M * math.cos(st.heading_rad)
            ay = y + _LOOKAHEAD_M * math.sin(st.heading_rad)
            if not (x_lo < ax < x_hi and y_lo < ay < y_hi):
                mid_err = (math.atan2(cy - y, cx - x) - st.heading_rad + math.pi) % two_pi - math.pi
                if abs(mid_err) < abs(err) or abs(err) < math.pi / 2:
                    err = mid_err
            if st.pause_left_s > 0:
                target = 0.0
                st.pause_left_s -= dt
            else:
                target = g.preferred_speed_mps * min(1.5, max(0.5, st.speed_factor))
                target *= max(0.2, math.cos(min(abs(err), math.pi / 2)))
                # slow down when heading for the zone's edge, so the turn back is tight and smooth
                ch, sh = math.cos(st.heading_rad), math.sin(st.heading_rad)
                exit_m = min((x_hi - x) / ch if ch > 1e-9 else (x_lo - x) / ch if ch < -1e-9 else 1e9,
                             (y_hi - y) / sh if sh > 1e-9 else (y_lo - y) / sh if sh < -1e-9 else 1e9)
                target *= min(1.0, max(0.15, exit_m / _EDGE_SLOWDOWN_M))
            st.speed_mps = max(0.0, st.speed_mps + min(dv_max, max(-dv_max, target - st.speed_mps)))
            # heading wander: a smooth random turn rate on top of the steering
            st.wander_rate_rad_s = st.wander_rate_rad_s * rho_w + wander_kick * n1
            if st.speed_mps > 0.05 or st.pause_left_s <= 0:  # people also turn on the spot
                turn = (min(max_turn, max(-max_turn, 3.0 * err)) + st.wander_rate_rad_s) * dt
                st.heading_rad = (st.heading_rad + turn + math.pi) % two_pi - math.pi
            # stay inside: the speed towards an edge is limited in proportion to the distance left,
            # so the walker eases along it instead of bumping into it
            vx = st.speed_mps * math.cos(st.heading_rad)
            vy = st.speed_mps * math.sin(st.heading_rad)
            vx = min(vx, _EDGE_GAIN_HZ * (x_hi - x)) if vx > 0 else max(vx, -_EDGE_GAIN_HZ * (x - x_lo))
            vy = min(vy, _EDGE_GAIN_HZ * (y_hi - y)) if vy > 0 else max(vy, -_EDGE_GAIN_HZ * (y - y_lo))
            # gait: stride frequency from speed and a speed-dependent stride length
            stride = 0.0
            if st.speed_mps > 0.02:
                stride = g.stride_length_m * min(1.4, max(0.3, st.speed_mps / g.preferred_speed_mps)) ** 0.5
            prev_phase = st.gait_phase
            if stride > 0:
                st.gait_phase = (st.gait_phase + st.speed_mps / stride * dt) % 1.0
            out["t"][i] = st.frame * dt
            out["x"][i], out["y"][i] = x, y
            out["vx"][i], out["vy"][i] = vx, vy
            out["v"][i] = math.hypot(vx, vy)
            out["h"][i] = st.heading_rad
            out["ph"][i] = st.gait_phase
            out["sl"][i] = stride
            strike[i] = st.gait_phase < prev_phase
            stance[i] = st.gait_phase < g.stance_fraction or stride == 0
            paused[i] = st.pause_left_s > 0 and st.speed_mps < 0.05
            x = min(x_hi, max(x_lo, x + vx * dt))
            y = min(y_hi, max(y_lo, y + vy * dt))
            st.frame += 1
        st.position = np.array([x, y])
        st.waypoint = np.array([wx, wy])
        return Walk(
            t_s=out["t"],
            position=np.stack([out["x"], out["y"]], axis=1),
            velocity=np.stack([out["vx"], out["vy"]], axis=1),
            speed_mps=out["v"],
            heading_rad=out["h"],
            gait_phase=out["ph"],
            stance=stance,
            heel_strike=strike,
            stride_length_m=out["sl"],
            paused=paused,
            rate_hz=self.rate_hz,
            stance_fraction=g.stance_fraction,
        )


class Presence:
    """When the walker is in the room: absences alternate with stays, exponential durations, the
    absences `absent_fraction` of the time on average (mean absence `mean_absent_s`). A function of
    time only, drawn in fixed blocks, so it does not depend on how a recording is cut. `stream` > 0
    gives another walker's comings and goings for the same seed (the other people in the room);
    `option` names the setting in the error for a bad fraction."""

    def __init__(self, absent_fraction: float = 0.0, *, seed: int = 0, mean_absent_s: float = 30.0, stream: int = 0,
                 option: str = "--absent-fraction") -> None:
        if not (0.0 <= absent_fraction < 1.0) or not np.isfinite(absent_fraction):
            raise UserError(f"{option} must be in [0, 1), got {absent_fraction}")
        self.absent_fraction = float(absent_fraction)
        self.mean_absent_s = float(mean_absent_s)
        self.mean_present_s = mean_absent_s * (1.0 - absent_fraction) / max(absent_fraction, 1e-12)
        self._rng = np.random.default_rng([seed, 0xAB5] if stream == 0 else [seed, 0xAB5, int(stream)])
        self.first_absent = bool(self._rng.uniform() < absent_fraction)
        self._edges = np.zeros(0)  # times at which the state flips

    def _extend(self, horizon_s: float) -> None:
        while not self._edges.size or self._edges[-1] < horizon_s:
            k = len(self._edges)
            absent_first = self.first_absent == (k % 2 == 0)
            means = np.where((np.arange(64) % 2 == 0) == absent_first, self.mean_absent_s, self.mean_present_s)
            last = self._edges[-1] if self._edges.size else 0.0
            self._edges = np.concatenate([self._edges, last + np.cumsum(self._rng.exponential(means))])

    def present(self, t_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        if self.absent_fraction == 0.0:
            return np.ones(t.shape, dtype=bool)
        self._extend(float(t.max(initial=0.0)) + 1.0)
        flips = np.searchsorted(self._edges, t, side="right")
        absent = (flips % 2 == 0) == self.first_absent
        return ~absent


def swing_profile(gait_phase: np.ndarray, stance_fraction: float) -> np.ndarray:
    """Foot speed / body speed over the gait cycle: 0 in stance, a raised cosine in swing, mean 1."""
    u = (np.asarray(gait_phase) - stance_fraction) / (1.0 - stance_fraction)
    swing = (u >= 0) & (u < 1)
    return np.where(swing, (1.0 - np.cos(2 * np.pi * np.clip(u, 0, 1))) / (1.0 - stance_fraction), 0.0)


def _swing_cumulative(u: float) -> float:
    """Share of the swing distance covered at swing fraction u (integral of 1 - cos 2 pi u)."""
    return u - math.sin(2 * math.pi * u) / (2 * math.pi)


class PdrModel:
    """Velocity as a foot-mounted IMU with zero-velocity updates reports it.

    The foot stands still in stance; in swing it moves, with a raised-cosine speed profile, from
    where it landed to where it lands next, half a stance ahead of the body's position at the next
    heel strike (aimed at causally, from the body's current position and velocity). So over whole strides the foot's
    displacement is the body's, inside a stride it is not (the body passes the standing foot).
    On top: a scale error of 1-3 % (random sign), a heading drift of a few degrees per minute plus
    a random walk, white noise. Stateful so that consecutive walks continue one foot and one drift.
    """

    def __init__(self, person: Person, *, seed: int = 0) -> None:
        self.err = person.pdr
        self.rng = np.random.default_rng([seed, 0x9D4])
        lo, hi = self.err.scale_error_range
        self.scale = 1.0 + self.rng.choice([-1.0, 1.0]) * self.rng.uniform(lo, hi)
        self.drift_rad_per_s = np.radians(self.rng.normal(0.0, self.err.heading_drift_dpm_sigma)) / 60.0
        self.heading_err_rad = 0.0
        self.foot_xy: np.ndarray | None = None

    def foot_velocity(self, walk: Walk) -> np.ndarray:
        """(n, 2) true velocity of the IMU foot (no sensor errors)."""
        n = len(walk)
        dt = 1.0 / walk.rate_hz
        sf = walk.stance_fraction
        if self.foot_xy is None and n:
            self.foot_xy = walk.position[0].astype(float).copy()
        if not n:
            return np.zeros((0, 2))
        fx, fy = float(self.foot_xy[0]), float(self.foot_xy[1])
        out = np.zeros((n, 2))
        swing = np.flatnonzero((walk.gait_phase >= sf) & (walk.stride_length_m > 0) & (walk.speed_mps > 0))
        phase_l, stride_l, speed_l = (walk.gait_phase[swing].tolist(), walk.stride_length_m[swing].tolist(),
                                      walk.speed_mps[swing].tolist())
        pos_l, vel_l = walk.position[swing].tolist(), walk.velocity[swing].tolist()
        for j, i in enumerate(swing.tolist()):
            phase, stride, speed = phase_l[j], stride_l[j], speed_l[j]
            rate = speed / stride
            u0 = (phase - sf) / (1 - sf)
            u1 = min(1.0, (phase + rate * dt - sf) / (1 - sf))
            # it lands ahead of the body by half the distance the body covers during stance,
            # so that the body passes over the standing foot in mid-stance
            lead_s = (1.0 - phase) / rate + 0.5 * sf * stride / speed
            tx = pos_l[j][0] + vel_l[j][0] * lead_s
            ty = pos_l[j][1] + vel_l[j][1] * lead_s
            g0 = _swing_cumulative(u0)
            share = (_swing_cumulative(u1) - g0) / max(1.0 - g0, 1e-9)
            sx, sy = (tx - fx) * share, (ty - fy) * share
            fx, fy = fx + sx, fy + sy
            out[i] = (sx / dt, sy / dt)
        self.foot_xy = np.array([fx, fy])
        return out

    def velocity(self, walk: Walk) -> np.ndarray:
        n = len(walk)
        dt = 1.0 / walk.rate_hz
        foot = self.foot_velocity(walk)
        self.foot_velocity_ = foot  # the error-free foot velocity of the last call, for checks
        swing = np.linalg.norm(foot, axis=1) > 0
        steps = self.drift_rad_per_s * dt + np.radians(self.err.heading_random_walk_dpsm) / np.sqrt(60.0) * np.sqrt(dt) * self.rng.standard_normal(n)
        heading_err = self.heading_err_rad + np.cumsum(steps)
        self.heading_err_rad = float(heading_err[-1]) if n else self.heading_err_rad
        c, s = np.cos(heading_err), np.sin(heading_err)
        vx = self.scale * (c * foot[:, 0] - s * foot[:, 1])
        vy = self.scale * (s * foot[:, 0] + c * foot[:, 1])
        sigma = np.where(swing, self.err.noise_swing_mps, self.err.noise_stance_mps)
        noise = self.rng.standard_normal((n, 2)) * sigma[:, None]
        return (np.stack([vx, vy], axis=1) + noise).astype(np.float32)
