"""Raw simulated foot IMU -> gaitmap RtsKalman -> velocity, through the API and `pcc pdr`.

gaitmap's kernels compile with numba on the first call of a process (~20 s here), so every test
that runs the filter lives in this module and shares that one compilation.
"""

import json

import h5py
import numpy as np
import pytest

from pcc.cli import main
from pcc.models.pdr import kalman
from pcc.models.pdr.io import ImuSamples, read_imu, write_imu, write_imu_csv
from pcc.models.pdr.pipeline import estimate_velocity
from pcc.simulator.foot_imu import simulate_foot_imu
from tests.support.h5reads import record_reads
from tests.support.walks import window_errors


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 30 s simulated recording with its foot IMU (`pcc simulate --imu`)."""
    path = tmp_path_factory.mktemp("pdr") / "walk.h5"
    assert main(["simulate", "--out", str(path), "--person", "P0", "--minutes", "0.5", "--seed", "4",
                 "--imu", "--quiet"]) == 0
    with h5py.File(path) as f:
        assert {"t", "acc", "gyr"} <= set(f["imu"])
        return path, f["t"][...], f["position"][...].astype(np.float64)


def test_pcc_pdr_writes_velocity_close_to_the_truth(recording, tmp_path, capsys):
    src, t, position = recording
    path = tmp_path / "a.h5"
    path.write_bytes(src.read_bytes())
    first = kalman.first_call_in_process()
    assert main(["pdr", "--data", str(path), "--time-offset-s", "0"]) == 0
    out, err = capsys.readouterr()
    if first:
        assert "numba compiles" in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["frames"] == len(t) and summary["frames_without_velocity"] == 0
    assert summary["time_offset_source"] == "given"
    with h5py.File(path) as f:
        v = f["velocity"][...]
        assert v.dtype == np.float32 and v.shape == (len(t), 2)
        assert f["velocity"].attrs["time_offset_s"] == 0.0
    errors, _ = window_errors(t, v.astype(np.float64), position)
    assert len(errors) > 10
    assert np.median(errors) < 0.03  # measured ~1 %; published foot PDR 0.3-1 % of distance walked
    walked = np.sum(np.linalg.norm(np.diff(position[::40], axis=0), axis=1))
    assert summary["distance_m"] == pytest.approx(walked, rel=0.08)


@pytest.mark.parametrize("shift_s", [2.0, -1.5])
def test_clock_offset_is_estimated_from_imu_and_cirs_never_from_position(recording, tmp_path, capsys, shift_s):
    """The IMU clock shifted by a known offset; `pcc pdr` finds it from the PDR speed and the CIR
    activity alone, reads no `position` when the recording has one, and gives the same result
    when it has none (the label-free path)."""
    src, t, _ = recording
    with_truth, without = tmp_path / "with.h5", tmp_path / "without.h5"
    with_truth.write_bytes(src.read_bytes())
    imu = read_imu(with_truth)
    imu.t_s = imu.t_s - shift_s  # t_gateway = t_imu + shift_s
    imu.rate_hz = 200.0
    write_imu(with_truth, imu)
    without.write_bytes(with_truth.read_bytes())
    with h5py.File(without, "a") as f:
        del f["position"]
    summaries = {}
    for path in (with_truth, without):
        with record_reads() as reads:
            assert main(["pdr", "--data", str(path)]) == 0
        assert "/position" not in reads.names() and "/cir" in reads.names()
        summaries[path.name] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    a, b = summaries["with.h5"], summaries["without.h5"]
    assert a["time_offset_source"] == "cir"
    assert a["time_offset_s"] == pytest.approx(shift_s, abs=0.25)  # a 30 s walk; minutes give ms (docs/pdr.md)
    assert {k: v for k, v in a.items() if k != "seconds"} == {k: v for k, v in b.items() if k != "seconds"}
    with h5py.File(with_truth) as fa, h5py.File(without) as fb:
        np.testing.assert_array_equal(fa["velocity"][...], fb["velocity"][...])


def test_units_off_by_a_factor_fail_the_command_with_one_line(recording, tmp_path, capsys):
    src, _, _ = recording
    imu = read_imu(src)
    csv_path = tmp_path / "imu.csv"
    write_imu_csv(csv_path, imu, acc_unit="mps2", gyr_unit="rads")
    text = csv_path.read_text().replace("_rads", "_dps")  # rad/s values, header says deg/s
    csv_path.write_text(text)
    data = tmp_path / "c.h5"
    data.write_bytes(src.read_bytes())
    assert main(["pdr", "--data", str(data), "--imu", str(csv_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "looks like the gyroscope is in rad/s" in err[-1]
    with h5py.File(data) as f:
        assert np.array_equal(f["velocity"][...], h5py.File(src)["velocity"][...])  # nothing lost


def test_a_gap_fails_unless_allowed_and_then_its_frames_have_no_velocity(recording, tmp_path, capsys):
    src, t, _ = recording
    imu = read_imu(src)
    keep = np.ones(len(imu.t_s), dtype=bool)
    lo, hi = 2400, 2800  # 2 s lost, 12 s into the walk
    keep[lo:hi] = False
    csv_path = tmp_path / "gap.csv"
    write_imu_csv(csv_path, ImuSamples(imu.t_s[keep], imu.acc_mps2[keep], imu.gyr_dps[keep]))
    data = tmp_path / "d.h5"
    data.write_bytes(src.read_bytes())
    assert main(["pdr", "--data", str(data), "--imu", str(csv_path), "--time-offset-s", "0"]) == 2
    assert "1 gap(s), 400 samples missing" in capsys.readouterr().err
    assert main(["pdr", "--data", str(data), "--imu", str(csv_path), "--time-offset-s", "0", "--allow-gaps"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["sections"] == 2 and summary["frames_without_velocity"] > 0
    with h5py.File(data) as f:
        v = f["velocity"][...]
    in_gap = (t > imu.t_s[lo - 1] + 0.05) & (t < imu.t_s[hi] - 0.05)  # 50 ms: one superframe's slack
    assert np.isnan(v[in_gap]).all()
    assert np.isfinite(v[t < imu.t_s[lo - 1] - 1.0]).all()
    assert "velocity is NaN" in err


def test_api_on_a_second_person_and_bad_overlap(recording):
    from tests.support.walks import sim_walk

    _, person, w = sim_walk(25.0, person="P2", seed=8)
    imu = simulate_foot_imu(w, person, seed=3)
    result = estimate_velocity(ImuSamples(imu.t_s, imu.acc_mps2, imu.gyr_dps, 200.0), w.t_s, time_offset_s=0.0)
    errors, _ = window_errors(w.t_s, result.velocity_mps.astype(np.float64), w.position)
    assert np.median(errors) < 0.03
    assert result.alignment.pca_explained > 0.8
    from pcc.errors import UserError

    with pytest.raises(UserError, match="does not overlap"):
        estimate_velocity(ImuSamples(imu.t_s, imu.acc_mps2, imu.gyr_dps, 200.0), w.t_s, time_offset_s=1000.0)
