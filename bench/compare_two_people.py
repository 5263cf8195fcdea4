"""Tracking two people: tried, measured, not shipped (docs/people.md "Two people").

    OMP_NUM_THREADS=1 python bench/compare_two_people.py      (about 10 minutes on one core)

Two people (P1 and P2) walk together for 4 minutes in each of two sessions neither model saw;
every 0.5 s window of the residual against the session's empty room is given to four ways of
placing two people, each scored by the mean distance of the two estimates to the two true
positions (the better of the two assignments):

* `chart`: the shipped chart on the two-person residual, its one position given to both (what
  the gateway published before the count), and its distance to the nearer person;
* `backprojection`: geometry only, no training: each floor point's echo delays on every link
  (direct, and via each wall) sample the residual's log shape; the best point is the first
  person, the taps its echoes reach are taken out and the best point at least 0.8 m from it is
  the second (a CLEAN in the delay domain);
* `fingerprints`: supervised, an upper bound of what a model of one body's residual could do: the
  mean residual of every 0.25 m cell from recordings of P0 alone with its true positions (three
  sessions of the training days), and each two-person window fitted as the sum of two cells
  (coordinate descent from the best single cell);
* `zone centre` for both: the error of knowing nothing.
"""

from __future__ import annotations

import json
import time

import numpy as np

from pcc.constants import LINKS, SPEED_OF_LIGHT_MPS, TAP_PERIOD_NS
from pcc.models.people import residuals
from pcc.runtime import affine
from pcc.runtime.background import align_reports, empty_room_background
from pcc.runtime.model_dir import load_model_dir
from pcc.runtime.people import window_means
from pcc.runtime.preprocessing import CirPreprocessor
from pcc.simulator import load_scenario, simulate_recording

WINDOW = 20  # 0.5 s, the count's window
STEP = 20
CELL_M = 0.25
EMPTY_S = 10.0
TABLE = [(10, 301), (11, 302), (12, 303)]  # P0 alone, true positions: the fingerprint table
TEST = [(4, 81), (5, 82)]  # P1 and P2 together
MINUTES = 4.0


def session_residuals(person, session: int, seed: int, **kw):
    rec = simulate_recording("office", person, minutes=MINUTES, seed=seed, pdr=False, session=session, **kw)
    empty = simulate_recording("office", None, minutes=EMPTY_S / 60, seed=seed + 1000, pdr=False, session=session)
    tap = rec.meta.first_path_tap
    aligned_empty = align_reports(empty.cir, empty.extras["fp_index"], tap)
    bg = empty_room_background(aligned_empty)
    return rec, bg, residuals(rec.cir, rec.extras["fp_index"], bg, tap)


class Geometry:
    """Echo delays (window taps) of every floor point of the walking zone on every link."""

    def __init__(self, scenario, grid_m: float = 0.1, height_m: float = 1.26) -> None:
        zone = scenario.zone
        gx, gy = np.meshgrid(np.arange(zone.x_m[0], zone.x_m[1] + 1e-9, grid_m),
                             np.arange(zone.y_m[0], zone.y_m[1] + 1e-9, grid_m))
        self.points = np.stack([gx.ravel(), gy.ravel()], axis=1)
        p = np.concatenate([self.points, np.full((len(self.points), 1), height_m)], axis=1)
        node = {n.id: np.array([n.x, n.y, n.z]) for n in scenario.node_infos}
        sx, sy, _ = scenario.room.size_m
        tap = scenario.radio.first_path_tap

        def taps(a, b, base):
            return tap + (np.linalg.norm(p - a, axis=1) + np.linalg.norm(p - b, axis=1) - base) / SPEED_OF_LIGHT_MPS * 1e9 / TAP_PERIOD_NS

        direct, bounce = [], []
        for link in LINKS:
            a, b = (node[int(i)] for i in link.split("-"))
            base = np.linalg.norm(a - b)
            direct.append(taps(a, b, base))
            per = []
            for axis, wall in ((0, 0.0), (0, sx), (1, 0.0), (1, sy)):
                for end in (0, 1):
                    m = (a if end == 0 else b).copy()
                    m[axis] = 2 * wall - m[axis]
                    per.append(taps(m, b, base) if end == 0 else taps(a, m, base))
            bounce.append(per)
        self.direct = np.array(direct)  # (L, G)
        self.bounce = np.array(bounce)  # (L, 8, G)
        self._rows = np.arange(len(LINKS))[:, None]

    def sample(self, r: np.ndarray, k: np.ndarray) -> np.ndarray:
        k0 = np.clip(np.floor(k).astype(int), 0, r.shape[1] - 2)
        f = np.clip(k - k0, 0.0, 1.0)
        return r[self._rows, k0] * (1 - f) + r[self._rows, k0 + 1] * f

    def two(self, window_mean: np.ndarray, half_width_taps: float = 2.5, apart_m: float = 0.8):
        r = np.log1p(window_mean / 0.01)
        r = np.maximum(r - np.median(r, axis=1, keepdims=True), 0.0)
        first = int(np.argmax(self.sample(r, self.direct).mean(axis=0)))
        taps = np.arange(r.shape[1])[None, :]
        keep = np.abs(taps - self.direct[:, first][:, None]) > half_width_taps
        for j in range(self.bounce.shape[1]):
            keep &= np.abs(taps - self.bounce[:, j, first][:, None]) > half_width_taps
        image = self.sample(r * keep, self.direct).mean(axis=0)
        image[np.linalg.norm(self.points - self.points[first], axis=1) <= apart_m] = -np.inf
        return self.points[first], self.points[int(np.argmax(image))]


class Fingerprints:
    """The mean window residual of each floor cell, from one person with true positions."""

    def __init__(self, zone) -> None:
        self.x0, self.y0 = zone.x_m[0], zone.y_m[0]
        self.nx = int(round((zone.x_m[1] - zone.x_m[0]) / CELL_M)) + 1
        self.ny = int(round((zone.y_m[1] - zone.y_m[0]) / CELL_M)) + 1
        self.centres = np.array([[self.x0 + i * CELL_M, self.y0 + j * CELL_M] for i in range(self.nx) for j in range(self.ny)])
        self.sum = np.zeros((len(self.centres), len(LINKS) * 90))
        self.n = np.zeros(len(self.centres))

    def cell(self, xy: np.ndarray) -> int:
        i = int(np.clip(round((xy[0] - self.x0) / CELL_M), 0, self.nx - 1))
        j = int(np.clip(round((xy[1] - self.y0) / CELL_M), 0, self.ny - 1))
        return i * self.ny + j

    def add(self, window_mean: np.ndarray, xy: np.ndarray) -> None:
        c = self.cell(xy)
        self.sum[c] += window_mean.reshape(-1)
        self.n[c] += 1

    def finish(self) -> None:
        self.table = self.sum / np.maximum(self.n, 1)[:, None]
        self.known = self.n > 0

    def _best(self, r: np.ndarray, other: np.ndarray | float = 0.0) -> int:
        d = ((r[None] - other - self.table) ** 2).sum(axis=1)
        d[~self.known] = np.inf
        return int(np.argmin(d))

    def two(self, window_mean: np.ndarray):
        r = window_mean.reshape(-1)
        a = self._best(r)
        b = self._best(r, self.table[a])
        for _ in range(3):
            a = self._best(r, self.table[b])
            b = self._best(r, self.table[a])
        return self.centres[a], self.centres[b]


def pair_error(a, b, t1, t2) -> float:
    return min(np.linalg.norm(a - t1) + np.linalg.norm(b - t2), np.linalg.norm(a - t2) + np.linalg.norm(b - t1)) / 2


def main() -> dict:
    t_start = time.perf_counter()
    scenario = load_scenario("office")
    geometry = Geometry(scenario)
    prints = Fingerprints(scenario.zone)
    for session, seed in TABLE:
        rec, _, res = session_residuals("P0", session, seed)
        means = window_means(res, WINDOW)
        for end in range(WINDOW, len(res) + 1, 5):
            xy = rec.position[end - 1]
            if np.isfinite(rec.position[end - WINDOW: end]).all():
                prints.add(means[end - WINDOW], xy)
    prints.finish()
    model = load_model_dir("models/pretrained")
    from pcc.models.evaluate import run_onnx

    errors: dict[str, list[float]] = {"chart": [], "chart, to the nearer person": [], "backprojection": [], "fingerprints": [],
                                      "zone centre": []}
    centre = np.array([np.mean(scenario.zone.x_m), np.mean(scenario.zone.y_m)])
    for session, seed in TEST:
        rec, bg, res = session_residuals("P1", session, seed, others=1, other_people=["P2"])
        pre = CirPreprocessor.from_model_info(model.info).with_background(bg)
        chart = run_onnx(model, pre.transform(rec.cir, fp_index=rec.extras["fp_index"]))
        xy_chart = affine.apply(np.array(model.info.transform.matrix), chart)
        means = window_means(res, WINDOW)
        for end in range(WINDOW, len(res) + 1, STEP):
            t1, t2 = rec.position[end - 1], rec.extras["others_position"][end - 1, 0]
            c = xy_chart[end - WINDOW: end].mean(axis=0)
            errors["chart"].append(pair_error(c, c, t1, t2))
            errors["chart, to the nearer person"].append(min(np.linalg.norm(c - t1), np.linalg.norm(c - t2)))
            errors["backprojection"].append(pair_error(*geometry.two(means[end - WINDOW]), t1, t2))
            errors["fingerprints"].append(pair_error(*prints.two(means[end - WINDOW]), t1, t2))
            errors["zone centre"].append(pair_error(centre, centre, t1, t2))
    out = {k: {"mean_m": round(float(np.mean(v)), 3), "median_m": round(float(np.median(v)), 3),
               "p90_m": round(float(np.percentile(v, 90)), 3)} for k, v in errors.items()}
    print("| method | mean error of the two (m) | median | p90 |")
    print("| --- | --- | --- | --- |")
    for k, v in out.items():
        print(f"| {k} | {v['mean_m']} | {v['median_m']} | {v['p90_m']} |")
    out["windows"] = len(errors["chart"])
    out["seconds"] = round(time.perf_counter() - t_start, 1)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
