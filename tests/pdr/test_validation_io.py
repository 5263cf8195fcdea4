"""Bad input is caught with a clear message; CSV and HDF5 round trips keep every sample."""

import h5py
import numpy as np
import pytest

from pcc.errors import UserError
from pcc.models.pdr.io import ImuSamples, read_imu, read_imu_csv, write_imu, write_imu_csv
from pcc.models.pdr.validation import check_imu
from pcc.simulator.foot_imu import simulate_foot_imu
from tests.support.walks import sim_walk


@pytest.fixture(scope="module")
def imu():
    _, person, w = sim_walk(12.0, seed=5)
    return simulate_foot_imu(w, person, seed=2)


def samples(imu, acc_factor=1.0, gyr_factor=1.0, t=None) -> ImuSamples:
    return ImuSamples(imu.t_s if t is None else t, imu.acc_mps2 * acc_factor, imu.gyr_dps * gyr_factor,
                      source="test")


def test_good_data_passes_and_reports_what_it_measured(imu):
    check = check_imu(samples(imu))
    assert check.rate_hz == pytest.approx(200.0)
    assert check.acc_median_norm_mps2 == pytest.approx(9.81, rel=0.1)
    assert 200 < check.gyr_p99_dps < 2000
    assert check.gaps == ()


def test_acc_in_g_is_detected(imu):
    with pytest.raises(UserError, match=r"looks like the accelerometer is in g, not m/s\^2"):
        check_imu(samples(imu, acc_factor=1 / 9.80665))


def test_acc_in_mg_is_detected(imu):
    with pytest.raises(UserError, match="in mg"):
        check_imu(samples(imu, acc_factor=1000 / 9.80665))


def test_gyro_in_rad_per_s_is_detected(imu):
    with pytest.raises(UserError, match="looks like the gyroscope is in rad/s, not deg/s"):
        check_imu(samples(imu, gyr_factor=np.pi / 180))


def test_gyro_in_mdps_is_refused(imu):
    with pytest.raises(UserError, match="mdeg/s"):
        check_imu(samples(imu, gyr_factor=1000.0))


def test_a_gap_is_reported_with_where_and_how_long(imu):
    keep = np.ones(len(imu.t_s), dtype=bool)
    keep[1000:1060] = False  # 300 ms lost at t0 + 5 s
    s = ImuSamples(imu.t_s[keep], imu.acc_mps2[keep], imu.gyr_dps[keep], source="test")
    with pytest.raises(UserError) as err:
        check_imu(s)
    msg = str(err.value)
    assert "1 gap(s), 60 samples missing" in msg
    assert f"t={imu.t_s[999]:.3f} s (305 ms)" in msg
    assert "does not interpolate" in msg
    check = check_imu(s, allow_gaps=True)
    assert len(check.gaps) == 1 and check.gaps[0].samples_missing == 60


def test_one_dropped_sample_is_a_gap_too(imu):
    keep = np.ones(len(imu.t_s), dtype=bool)
    keep[500] = False
    with pytest.raises(UserError, match="1 gap"):
        check_imu(ImuSamples(imu.t_s[keep], imu.acc_mps2[keep], imu.gyr_dps[keep]))


def test_clock_faults_nan_and_standing_still(imu):
    t = imu.t_s.copy()
    t[300] = t[298]
    with pytest.raises(UserError, match="timestamps do not increase at sample 300"):
        check_imu(samples(imu, t=t))
    with pytest.raises(UserError, match="sample rate"):
        check_imu(samples(imu, t=imu.t_s * 1000.0))  # milliseconds in a seconds column
    acc = imu.acc_mps2.copy()
    acc[42, 1] = np.nan
    with pytest.raises(UserError, match="acc holds NaN.*sample 42"):
        check_imu(ImuSamples(imu.t_s, acc, imu.gyr_dps))
    n = len(imu.t_s)
    still = ImuSamples(imu.t_s, np.tile([0.0, 0.0, 9.81], (n, 1)), np.zeros((n, 3)))
    with pytest.raises(UserError, match="no walking"):
        check_imu(still)
    with pytest.raises(UserError, match="at least 5 s"):
        check_imu(ImuSamples(imu.t_s[:400], imu.acc_mps2[:400], imu.gyr_dps[:400]))


def test_csv_round_trip_in_stated_units(imu, tmp_path):
    for acc_unit, gyr_unit in (("mps2", "dps"), ("g", "rads")):
        path = tmp_path / f"imu_{acc_unit}_{gyr_unit}.csv"
        write_imu_csv(path, imu, acc_unit=acc_unit, gyr_unit=gyr_unit)
        header = path.read_text().splitlines()[0]
        assert header.startswith(f"t_s,acc_x_{acc_unit},") and header.endswith(f"gyr_z_{gyr_unit}")
        back = read_imu_csv(path)
        assert np.allclose(back.t_s, imu.t_s, atol=1e-6)
        assert np.allclose(back.acc_mps2, imu.acc_mps2, rtol=1e-6, atol=1e-5)
        assert np.allclose(back.gyr_dps, imu.gyr_dps, rtol=1e-6, atol=1e-4)
        check_imu(back)  # converted from the stated units: valid


def test_csv_whose_header_lies_about_units_is_caught(imu, tmp_path):
    path = tmp_path / "lies.csv"
    write_imu_csv(path, imu, acc_unit="g", gyr_unit="dps")  # values in g
    text = path.read_text().replace("_g,", "_mps2,", 3)  # ... header claims m/s^2
    path.write_text(text)
    with pytest.raises(UserError, match="looks like the accelerometer is in g"):
        check_imu(read_imu_csv(path))


def test_csv_header_errors(tmp_path):
    cases = {
        "t,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyr_x_dps,gyr_y_dps,gyr_z_dps": "time column named with its unit",
        "t_s,acc_x,acc_y,acc_z,gyr_x_dps,gyr_y_dps,gyr_z_dps": "acc_x_<unit>",
        "t_s,acc_x_mps2,acc_y_g,acc_z_mps2,gyr_x_dps,gyr_y_dps,gyr_z_dps": "use one of",
        "t_s,acc_x_ftps2,acc_y_ftps2,acc_z_ftps2,gyr_x_dps,gyr_y_dps,gyr_z_dps": "use one of",
    }
    for header, message in cases.items():
        path = tmp_path / "h.csv"
        path.write_text(header + "\n0,0,0,9.8,0,0,0\n")
        with pytest.raises(UserError, match=message):
            read_imu_csv(path)
    path = tmp_path / "bad_row.csv"
    path.write_text("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyr_x_dps,gyr_y_dps,gyr_z_dps\n0,0,0,9.8,0,0,x\n")
    with pytest.raises(UserError, match="not numeric"):
        read_imu_csv(path)
    with pytest.raises(UserError, match="does not exist"):
        read_imu_csv(tmp_path / "missing.csv")


def test_hdf5_round_trip_and_missing_group(imu, tmp_path):
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=np.arange(10.0))
    with pytest.raises(UserError, match="has no IMU samples"):
        read_imu(path)
    write_imu(path, imu)
    back = read_imu(path)
    assert back.rate_hz == 200.0
    assert np.array_equal(back.t_s, imu.t_s)
    assert np.allclose(back.acc_mps2, imu.acc_mps2, rtol=1e-6) and np.allclose(back.gyr_dps, imu.gyr_dps, rtol=1e-6)
    with h5py.File(path) as f:
        assert f["t"].shape == (10,)  # the rest of the recording is untouched
        assert f["imu/acc"].attrs["units"] == "m/s^2"
