"""PSINS turntable recordings (made by the PSINS toolbox under Octave) read, checked and detected."""

from pathlib import Path

import numpy as np
import pytest
import scipy.io
from numpy.testing import assert_allclose

from schedopt import earth, units
from schedopt.recording import check_recording, detect_schedule, psins_preset, read, write
from schedopt.recording.psins import euler_from_psins, euler_to_psins
from schedopt.rotation import mat_from_euler, small_angle_from_mat
from schedopt.spec import Site

DATA = Path(__file__).parent / "data" / "psins"
FILES = {"d1": DATA / "d1_single.mat", "d2": DATA / "d2_two_position.mat"}


@pytest.fixture(scope="module", params=sorted(FILES))
def rec(request):
    return read(FILES[request.param])


def _raw(name):
    return scipy.io.loadmat(FILES[name], squeeze_me=True, struct_as_record=False)


def test_reads_samples_and_interval(rec):
    raw = _raw("d1" if "d1" in rec.source else "d2")["imu"]
    assert rec.format == "psins-mat"
    assert len(rec) == raw.shape[0]
    assert_allclose(rec.sample_interval, 0.01, rtol=1e-12, atol=0)
    # Right-forward-up in the file and in schedopt: the columns pass unchanged.
    assert_allclose(rec.dtheta, raw[:, 0:3], rtol=0, atol=0)
    assert_allclose(rec.dvel, raw[:, 3:6], rtol=0, atol=0)
    assert_allclose(rec.times, raw[:, 6], rtol=0, atol=0)
    assert_allclose(rec.start_time, 0.01, rtol=0, atol=1e-12)


def test_site_and_truth_converted(rec):
    assert_allclose(rec.site.latitude, 34.25 * units.DEG, rtol=1e-14, atol=0)
    assert_allclose(rec.site.height, 400.0, rtol=0, atol=0)
    truth = rec.metadata["truth"]
    # PSINS yaw 30 deg counter-clockwise from north is heading 330 deg clockwise.
    assert_allclose(truth["initial_attitude"]["heading"], 330 * units.DEG, rtol=0, atol=1e-12)
    assert_allclose(truth["mat_nb"], mat_from_euler(0.0, 0.0, 330 * units.DEG), rtol=0, atol=1e-15)
    assert_allclose(truth["arw"], 0.0005 * units.DPSH, rtol=1e-12, atol=0)
    assert_allclose(truth["vrw"], 5 * units.UGPSHZ, rtol=1e-12, atol=0)
    assert_allclose(truth["lead_in"], 60.0, rtol=0, atol=0)
    times, mat_ns = rec.true_mat_ns()
    assert_allclose(mat_ns[0], truth["mat_nb"], rtol=0, atol=1e-15)
    final = truth["final_attitude"]
    assert_allclose(mat_ns[-1], mat_from_euler(final["pitch"], final["roll"], final["heading"]), rtol=0, atol=1e-12)
    if "d2" in rec.source:
        # Turning the IMU +180 deg (counter-clockwise) takes the heading from 330 to 150 deg.
        assert_allclose(final["heading"], 150 * units.DEG, rtol=0, atol=1e-12)


def test_lead_in_senses_the_converted_attitude(rec):
    """Mean gyro and accelerometer output on the lead-in equal the truth's Earth rate and
    gravity resolved in the IMU frame plus the injected biases, within 5 sigma of the noise."""
    truth = rec.metadata["truth"]
    site = rec.site
    n = int(round(60.0 / rec.sample_interval))
    T = n * rec.sample_interval
    w = rec.dtheta[:n].sum(axis=0) / T
    f = rec.dvel[:n].sum(axis=0) / T
    mat_sn = truth["mat_nb"].T
    assert_allclose(w, mat_sn @ site.rate_n + truth["gyro_bias"], rtol=0, atol=5 * truth["arw"] / np.sqrt(T))
    # PSINS's gravity and schedopt's WGS-84 normal gravity agree to well below the noise.
    assert_allclose(f, mat_sn @ -site.gravity_n + truth["accel_bias"], rtol=0, atol=5 * truth["vrw"] / np.sqrt(T))
    # The same test with PSINS's yaw taken as a heading fails by far on the x (east-ish) axis.
    wrong = mat_from_euler(0.0, 0.0, 30 * units.DEG).T @ site.rate_n + truth["gyro_bias"]
    assert abs(w - wrong)[0] > 1000 * truth["arw"] / np.sqrt(T)


def test_psins_error_is_schedopt_phi(rec):
    """PSINS's qq2phi error of its own result is schedopt's small-angle phi of the same attitudes."""
    truth = rec.metadata["truth"]
    ref = rec.metadata["reference_result"]
    t, c = truth["final_attitude"], ref["final_attitude"]
    phi = small_angle_from_mat(mat_from_euler(t["pitch"], t["roll"], t["heading"]),
                               mat_from_euler(c["pitch"], c["roll"], c["heading"]))
    assert_allclose(phi, ref["error"], rtol=0, atol=1e-3 * units.ARCSEC)
    # At a level attitude the heading error (computed - true) is +phi_U.
    dpsi = np.angle(np.exp(1j * (c["heading"] - t["heading"])))
    assert_allclose(dpsi, ref["error"][2], rtol=0, atol=1e-3 * units.ARCSEC)


def test_static_lead_in_passes_checks_with_the_site(rec):
    truth = rec.metadata["truth"]
    report = check_recording(rec, lead_in_s=60.0, gyro_noise=truth["arw"], accel_noise=truth["vrw"])
    assert report.passed
    names = {(r.name, r.position) for r in report.results}
    assert {("gravity", 1), ("earth_rate", 1), ("earth_rate_vertical", 1), ("static_gyro", 1),
            ("static_accel", 1), ("lead_in", 1)} <= names
    # Tight gyro tolerance: the navigation-grade gyro still senses 15.04 deg/h within 0.05 deg/h.
    check_recording(rec, lead_in_s=60.0, gyro_bias_tolerance=0.05 * units.DPH)
    # The wrong hemisphere flips the vertical Earth rate: the check notices.
    south = Site(latitude=-rec.site.latitude, height=rec.site.height)
    report = check_recording(rec, site=south, lead_in_s=60.0, raise_on_failure=False)
    assert [r.name for r in report.failures][:1] == ["earth_rate_vertical"]


def test_detected_schedule_equals_truth(rec):
    truth = rec.metadata["truth"]
    det = detect_schedule(rec, lead_in_s=truth["lead_in"])
    assert len(det.positions) == truth["dwells"].size
    assert_allclose(det.angles, truth["index_angles"], rtol=0, atol=0.5 * units.DEG)
    assert_allclose(det.dwells, truth["dwells"], rtol=0, atol=0.5)
    assert det.axes == ("z",) * truth["dwells"].size
    assert_allclose(det.first_static, truth["lead_in"] + truth["dwells"][0], rtol=0, atol=0.5)
    if "d2" in rec.source:
        (tr,) = det.transitions
        assert tr.imu_axis == "+z"
        assert_allclose(tr.duration, truth["turn_time"], rtol=0, atol=0.5)
        # The summed gyro with the Earth rate removed gives the angle far better than 0.5 deg.
        assert_allclose(tr.angle, np.pi, rtol=0, atol=0.01 * units.DEG)
        assert_allclose(tr.peak_rate, 10 * units.DPS, rtol=1e-3, atol=0)
    else:
        assert det.transitions == ()
    sched = det.to_schedule()
    assert_allclose(sched.angles, det.angles, rtol=0, atol=0)
    assert_allclose(sched.total, det.dwells.sum() + sum(t.duration for t in det.transitions), rtol=0, atol=0.05)


def test_rewritten_psins_file_keeps_data_and_truth(rec, tmp_path):
    out = tmp_path / "copy.mat"
    write(rec, out, psins_preset())
    m = scipy.io.loadmat(out, squeeze_me=True, struct_as_record=False)
    raw = _raw("d1" if "d1" in rec.source else "d2")
    assert_allclose(m["imu"], raw["imu"], rtol=0, atol=0)
    # The avp written back is PSINS's own (yaw counter-clockwise, in (-180, 180] deg).
    assert_allclose(m["avp"][:, [0, 1, 2, 6, 7, 8, 9]], raw["avp"][:, [0, 1, 2, 6, 7, 8, 9]], rtol=0, atol=1e-12)
    assert_allclose(m["truth"].index_angles_deg, raw["truth"].index_angles_deg, rtol=0, atol=0)
    again = read(out)
    assert_allclose(again.dtheta, rec.dtheta, rtol=0, atol=0)
    assert_allclose(again.metadata["truth"]["mat_nb"], rec.metadata["truth"]["mat_nb"], rtol=0, atol=0)


def test_euler_conversion_round_trip_and_sense():
    rng = np.random.default_rng(3)
    e = np.column_stack([rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200), rng.uniform(0, 2 * np.pi, 200)])
    p = euler_to_psins(e)
    assert np.all((p[:, 2] > -np.pi) & (p[:, 2] <= np.pi))
    assert_allclose(euler_from_psins(p), e, rtol=0, atol=1e-12)
    # PSINS: C_b^n = Rz(yaw) Rx(pitch) Ry(roll); schedopt: Rz(-heading) Rx(pitch) Ry(roll).
    from schedopt.rotation import rot_x, rot_y, rot_z
    psins_mat = rot_z(p[:, 2]) @ rot_x(p[:, 0]) @ rot_y(p[:, 1])
    assert_allclose(psins_mat, mat_from_euler(e[:, 0], e[:, 1], e[:, 2]), rtol=0, atol=1e-12)


def test_earth_rate_magnitude_matches_wgs84():
    # The Earth-rate check's reference is 15.04 deg/h, the sidereal rate.
    assert_allclose(earth.RATE / units.DPH, 15.041, rtol=0, atol=1e-3)
