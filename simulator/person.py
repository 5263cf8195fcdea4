"""The walking person as a vertical cylinder: what it shadows and what it scatters.

Shadowing: a path segment that passes the body is diffracted around its two vertical edges, the
double vertical knife-edge model of Kunisch and Pamp (ICUWB 2008), which matched measured UWB
body shadowing: with the edges at Fresnel parameters v1 < v2 across the ray,
    E / E0 = 1 - (1 + j) / 2 * [(C(v2) - C(v1)) - j (S(v2) - S(v1))],
C and S the Fresnel integrals. A body of 0.16-0.24 m radius in the middle of a 5 m link gives
-7 to -12 dB; one close to a node gives more.

Scattering: the bistatic radar equation, amplitude lambda sqrt(sigma) / ((4 pi)^1.5 d1 d2), for
the path tx -> body -> rx and the one-bounce paths through each wall (tx -> wall -> body -> rx and
tx -> body -> wall -> rx). The RCS varies with the aspect (front and back larger than the sides),
with the swinging limbs, and fades out towards forward scatter, which the shadowing describes.
"""

from __future__ import annotations

import numpy as np
from scipy.special import fresnel

from pcc.simulator.config import Body, Scenario
from pcc.simulator.constants import SPEED_OF_LIGHT_MPS
from pcc.simulator.geometry import PLANE_AXIS, mirror, plane_roughness, roughness_factor

#: knife-edge contributions farther out than this Fresnel parameter are ignored (tapered from 3)
_V_CUTOFF = 3.0
_V_TAPER = 1.0
#: bistatic angle from which the echo fades into the shadow (forward scatter)
_FORWARD_START_DEG = 140.0
#: chest height as a fraction of body height: where the echo comes from
SCATTER_HEIGHT_FRACTION = 0.72


class Segments:
    """Straight path segments, prepared for fast distance tests against a vertical cylinder."""

    def __init__(self, start: np.ndarray, end: np.ndarray, wavelength_m: float, max_radius_m: float) -> None:
        self.start = np.asarray(start, dtype=float)
        self.end = np.asarray(end, dtype=float)
        d = self.end - self.start
        self.length_m = np.linalg.norm(d, axis=1)
        self.horiz_m = np.hypot(d[:, 0], d[:, 1])
        safe = np.where(self.horiz_m > 1e-9, self.horiz_m, 1.0)
        self.ux = (d[:, 0] / safe).astype(np.float32)
        self.uy = (d[:, 1] / safe).astype(np.float32)
        self.x0 = self.start[:, 0].astype(np.float32)
        self.y0 = self.start[:, 1].astype(np.float32)
        self.wavelength_m = wavelength_m
        # The smallest Fresnel scale of a segment is at its middle; beyond this the body never matters.
        k_min = np.sqrt(2.0 / wavelength_m * 4.0 / np.maximum(self.length_m, 1e-6))
        self.reach_m = (max_radius_m + _V_CUTOFF / k_min).astype(np.float32)
        self.vertical = self.horiz_m < 1e-6

    def shadow(self, xy: np.ndarray, body: Body) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Field factors of the segments the body at xy (F, 2) disturbs: (frame, segment, E) sparse."""
        px = xy[:, 0].astype(np.float32)[:, None]
        py = xy[:, 1].astype(np.float32)[:, None]
        dx = px - self.x0[None, :]
        dy = py - self.y0[None, :]
        along = dx * self.ux + dy * self.uy
        across = dx * self.uy - dy * self.ux
        cand = (np.abs(across) < self.reach_m) & (along > 0) & (along < self.horiz_m.astype(np.float32))
        cand &= ~self.vertical[None, :]
        f, s = np.nonzero(cand)
        if len(f) == 0:
            return f, s, np.zeros(0, dtype=np.complex128)
        t = along[f, s].astype(float) / self.horiz_m[s]
        z = self.start[s, 2] + t * (self.end[s, 2] - self.start[s, 2])
        inside = (z > 0.0) & (z < body.height_m)
        f, s, t = f[inside], s[inside], t[inside]
        off = across[f, s].astype(float)
        d1 = np.maximum(t * self.length_m[s], 1e-3)
        d2 = np.maximum((1 - t) * self.length_m[s], 1e-3)
        k = np.sqrt(2.0 / self.wavelength_m * (1.0 / d1 + 1.0 / d2))
        v1 = (off - body.radius_m) * k
        v2 = (off + body.radius_m) * k
        s1, c1 = fresnel(v1)
        s2, c2 = fresnel(v2)
        e = 1.0 - 0.5 * (1 + 1j) * ((c2 - c1) - 1j * (s2 - s1))
        clearance = (np.abs(off) - body.radius_m) * k
        taper = np.clip((_V_CUTOFF - clearance) / _V_TAPER, 0.0, 1.0)
        e = 1.0 + (e - 1.0) * taper
        return f, s, e


class EchoGeometry:
    """The transmitter and receiver of each link and their wall images, for the body's echoes."""

    WALLS = (0, 1, 2, 3)

    def __init__(self, scenario: Scenario, links: list[tuple[int, int]]) -> None:
        refl = scenario.room.reflection
        gammas = [refl.x_min, refl.x_max, refl.y_min, refl.y_max]
        src, dst, gain = [], [], []
        for tx_id, rx_id in links:
            tx = np.array([getattr(scenario.node(tx_id), a) for a in "xyz"])
            rx = np.array([getattr(scenario.node(rx_id), a) for a in "xyz"])
            s, d, g = [tx], [rx], [1.0]
            for w in self.WALLS:
                s.append(mirror(tx, w, scenario))
                d.append(rx)
                g.append(-gammas[w])
                s.append(tx)
                d.append(mirror(rx, w, scenario))
                g.append(-gammas[w])
            src.append(s)
            dst.append(d)
            gain.append(g)
        rough = plane_roughness(scenario)
        # which wall each echo bounces off, on which side of the body, and its roughness
        self._bounce_axis = np.array([-1] + [PLANE_AXIS[w] for w in self.WALLS for _ in (0, 1)])
        self._bounce_src_side = np.array([False] + [side == 0 for _ in self.WALLS for side in (0, 1)])
        self._bounce_h = np.array([0.0] + [rough[w] for w in self.WALLS for _ in (0, 1)])
        self.src = np.array(src)  # (L, V, 3)
        self.dst = np.array(dst)
        self.gain = np.array(gain)  # (L, V)
        self.carrier_hz = scenario.radio.carrier_hz
        self.wavelength_m = SPEED_OF_LIGHT_MPS / self.carrier_hz

    @property
    def n_paths(self) -> int:
        return self.src.shape[1]

    def echoes(
        self,
        xy: np.ndarray,
        heading_rad: np.ndarray,
        body: Body,
        limb_phase: np.ndarray | None = None,
        limb_activity: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Delays (F, L, V) in ns and complex amplitudes (F, L, V) of the body's echoes."""
        zc = SCATTER_HEIGHT_FRACTION * body.height_m
        c = np.concatenate([xy, np.full((len(xy), 1), zc)], axis=1)[:, None, None, :]
        a = self.src[None] - c  # (F, L, V, 3) body -> source
        b = self.dst[None] - c
        rho_a = np.hypot(a[..., 0], a[..., 1])
        rho_b = np.hypot(b[..., 0], b[..., 1])
        d1 = np.hypot(np.maximum(rho_a - body.radius_m, 0.05), a[..., 2])
        d2 = np.hypot(np.maximum(rho_b - body.radius_m, 0.05), b[..., 2])
        ua = a[..., :2] / np.maximum(rho_a, 1e-6)[..., None]
        ub = b[..., :2] / np.maximum(rho_b, 1e-6)[..., None]
        cos_beta = np.clip(np.sum(ua * ub, axis=-1), -1.0, 1.0)
        beta_deg = np.degrees(np.arccos(cos_beta))
        bis = ua + ub
        psi = np.arctan2(bis[..., 1], bis[..., 0])
        h = np.asarray(heading_rad)[:, None, None]
        rcs = body.rcs_m2 * (1.0 + body.rcs_aspect_variation * np.cos(2.0 * (psi - h)))
        if limb_phase is not None:
            act = 1.0 if limb_activity is None else np.asarray(limb_activity)[:, None, None]
            rcs = rcs * (1.0 + body.rcs_gait_modulation * act * np.sin(4 * np.pi * np.asarray(limb_phase))[:, None, None])
        fwd = np.clip((beta_deg - _FORWARD_START_DEG) / (180.0 - _FORWARD_START_DEG), 0.0, 1.0)
        rcs = rcs * np.cos(0.5 * np.pi * fwd) ** 2
        delay_ns = (d1 + d2) / SPEED_OF_LIGHT_MPS * 1e9
        gain = self.gain[None]
        if self._bounce_h.any():
            V = self._bounce_axis.size
            cos_inc = np.ones(a.shape[:3])
            for v in range(1, V):
                seg = a[:, :, v] if self._bounce_src_side[v] else b[:, :, v]
                cos_inc[:, :, v] = np.abs(seg[..., self._bounce_axis[v]]) / np.linalg.norm(seg, axis=-1)
            gain = gain * roughness_factor(self._bounce_h[None, None, :], cos_inc, self.wavelength_m)
        amp = (
            -gain
            * self.wavelength_m
            * np.sqrt(rcs)
            / ((4 * np.pi) ** 1.5 * d1 * d2)
            * np.exp(-2j * np.pi * self.carrier_hz * delay_ns * 1e-9)
        )
        return delay_ns, amp


def bistatic_delay_ns(scenario: Scenario, tx_id: int, rx_id: int, xy: tuple[float, float], body: Body) -> float:
    """Delay of the direct echo tx -> body -> rx, as the model defines it (for tests and plots)."""
    geo = EchoGeometry(scenario, [(tx_id, rx_id)])
    delay, _ = geo.echoes(np.array([xy], dtype=float), np.zeros(1), body)
    return float(delay[0, 0, 0])
