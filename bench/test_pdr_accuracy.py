"""PDR accuracy on simulated walks (make bench): `pcc pdr`'s velocity against the truth.

Prints, per person (5 min walks, office scenario, the recording and foot IMU `pcc simulate --imu` writes):
* 10 s windows: | |integrated PDR velocity| - |true displacement| | as a share of the distance
  walked in the window (median, 90th percentile), for `pcc pdr` and for the simulator's own
  velocity error model (the recording's `velocity` before `pcc pdr` replaces it);
* the filter alone: the reconstructed foot path against the simulated foot's, and the end-point
  error over the whole walk, heading aligned on the first 20 s;
* drift per minute: that end-point error and the heading drift, per minute walked;
* the clock offset, estimated after shifting the IMU clock by 2 s from the PDR speed and the CIR
  activity alone (what `pcc pdr` does; it never reads the reference positions).
docs/pdr.md quotes these figures.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from pcc.models.pdr.io import read_imu, write_imu
from pcc.models.pdr.pipeline import estimate_velocity
from pcc.models.pdr.resample import cir_activity
from pcc.simulator import MeshSimulator, load_person, load_scenario
from pcc.simulator.foot_imu import simulate_foot_imu
from pcc.simulator.recording import start_time_s, write_simulation
from tests.support.walks import window_errors

MINUTES = 5.0
PEOPLE = [("P0", 11), ("P1", 12), ("P2", 13)]


def _heading_aligned(est_xy: np.ndarray, true_xy: np.ndarray, n_fit: int) -> np.ndarray:
    """Rotate and translate the estimate so its first n_fit samples fit the truth best."""
    e = est_xy[:, 0] + 1j * est_xy[:, 1]
    g = true_xy[:, 0] + 1j * true_xy[:, 1]
    e0, g0 = e - e[0], g - g[0]
    rot = np.angle(np.sum(g0[:n_fit] * np.conj(e0[:n_fit])))
    a = e0 * np.exp(1j * rot) + g[0]
    return np.column_stack([a.real, a.imag])


def _heading_drift_dpm(t_s: np.ndarray, v_est: np.ndarray, v_true: np.ndarray, chunk_s: float = 30.0) -> float:
    """Slope of the heading difference between estimate and truth, degrees per minute."""
    rate = 1.0 / np.median(np.diff(t_s))
    n = int(chunk_s * rate)
    ze = v_est[:, 0] + 1j * v_est[:, 1]
    zt = v_true[:, 0] + 1j * v_true[:, 1]
    mids, angles = [], []
    for a in range(0, len(t_s) - n + 1, n):
        mids.append(t_s[a:a + n].mean())
        angles.append(np.angle(np.sum(zt[a:a + n] * np.conj(ze[a:a + n]))))
    angles = np.unwrap(angles)
    slope = np.polyfit(np.asarray(mids) - mids[0], np.rad2deg(angles), 1)[0]
    return float(slope * 60.0)


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_pdr_accuracy_on_simulated_walks(tmp_path):
    rows = []
    for name, seed in PEOPLE:
        path = tmp_path / f"{name}.h5"
        person = load_person(name)
        sim = MeshSimulator(load_scenario("office"), person, seed=seed)
        walk = write_simulation(path, sim, MINUTES, keep_walk=True)
        truth = simulate_foot_imu(walk, person, rate_hz=200.0, seed=seed)  # what `pcc simulate --imu` stores
        truth_t = truth.t_s + start_time_s(seed)
        write_imu(path, truth)
        with h5py.File(path, "a") as f:
            f["imu/t"][...] = truth_t
        with h5py.File(path) as f:
            t = f["t"][...]
            position = f["position"][...].astype(np.float64)
            sim_velocity = f["velocity"][...].astype(np.float64)
            cir = f["cir"][...]
        imu = read_imu(path)
        result = estimate_velocity(imu, t, time_offset_s=0.0)
        v = result.velocity_mps.astype(np.float64)
        err_pdr, _ = window_errors(t, v, position)
        err_sim, _ = window_errors(t, sim_velocity, position)

        # the filter alone: reconstructed foot vs the simulated foot
        sec = result.sections[0]
        i0 = int(np.searchsorted(imu.t_s, sec.t_s[0]))
        foot_true = truth.true_position_m[i0:i0 + len(sec.t_s), :2]
        foot_est = _heading_aligned(sec.foot_position_m[:, :2], foot_true, int(20 * 200))
        foot_path = float(np.sum(np.linalg.norm(np.diff(foot_true[::20], axis=0), axis=1)))
        est_path = float(np.sum(np.linalg.norm(np.diff(sec.foot_position_m[::20, :2], axis=0), axis=1)))
        minutes = (sec.t_s[-1] - sec.t_s[0]) / 60.0
        end_err = float(np.linalg.norm(foot_est[-1] - foot_true[-1]))
        body_est = _heading_aligned(np.cumsum(v, axis=0) / 40.0, position, 20 * 40)
        body_end_err = float(np.linalg.norm(body_est[-1] - position[-1]))
        drift = _heading_drift_dpm(t, v, np.gradient(position, t, axis=0))

        # clock offset: shift the IMU clock 2 s behind the gateway's and estimate it back
        imu.t_s = imu.t_s - 2.0
        off_cir = estimate_velocity(imu, t, cir_activity=cir_activity(cir, 40.0)).offset
        rows.append({
            "person": name,
            "minutes": round(minutes, 2),
            "walked_m": round(foot_path, 1),
            "window10s_median_pct": round(100 * float(np.median(err_pdr)), 2),
            "window10s_p90_pct": round(100 * float(np.percentile(err_pdr, 90)), 2),
            "sim_model_window10s_median_pct": round(100 * float(np.median(err_sim)), 2),
            "sim_model_window10s_p90_pct": round(100 * float(np.percentile(err_sim, 90)), 2),
            "foot_path_error_pct": round(100 * (est_path - foot_path) / foot_path, 2),
            "foot_end_error_m": round(end_err, 2),
            "foot_end_error_pct_of_distance": round(100 * end_err / foot_path, 2),
            "body_end_error_m": round(body_end_err, 2),
            "drift_m_per_min": round(end_err / minutes, 3),
            "heading_drift_deg_per_min": round(drift, 2),
            "offset_from_cir_err_s": round(off_cir.time_offset_s - 2.0, 3),
            "offset_cir_correlation": round(off_cir.correlation, 2),
        })
    print()
    keys = list(rows[0])
    print(" | ".join(keys))
    for r in rows:
        print(" | ".join(str(r[k]) for k in keys))
    med = float(np.median([r["window10s_median_pct"] for r in rows]))
    print(json.dumps({"window10s_median_pct_over_people": med, "rows": rows}))
    assert med < 3.0
    for r in rows:
        assert abs(r["offset_from_cir_err_s"]) < 0.1
