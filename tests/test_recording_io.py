"""Readers and writers of recorded IMU data: round trips, conversions against closed forms, clear errors."""

import json
import zipfile

import h5py
import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.problem import ProblemError
from schedopt.recording import (FORMATS, Recording, RecordingError, description_from_dict, iter_chunks, read,
                                schedopt_layout, write)
from test_recording_factories import synthetic

EXT = {"csv": "csv", "npz": "npz", "hdf5": "h5", "psins-mat": "mat"}


@pytest.fixture(scope="module")
def turned():
    rec, _, _ = synthetic(dwells=(20.0, 20.0), rate_hz=50.0)
    g = np.linspace(0.0, 1.0, len(rec))
    return Recording(rec.times, rec.dtheta, rec.dvel, rec.sample_interval, "synthetic", "memory", g,
                     dict(rec.metadata, gimbal_axis="z", note="turntable test", counts=[1, 2, 3]))


def _same(a, b, rtol=1e-12):
    assert len(a) == len(b)
    scale = np.max(np.abs(a.dtheta)), np.max(np.abs(a.dvel))
    assert_allclose(b.times, a.times, rtol=1e-14, atol=1e-12)
    assert_allclose(b.dtheta, a.dtheta, rtol=rtol, atol=rtol * scale[0])
    assert_allclose(b.dvel, a.dvel, rtol=rtol, atol=rtol * scale[1])
    assert_allclose(b.sample_interval, a.sample_interval, rtol=1e-12, atol=0)


LAYOUTS = {
    "default": {},
    "rates_frd_ms_start": {"kind": "rates", "gyro_unit": "deg/s", "accel_unit": "g", "axes": "frd",
                           "time_unit": "ms", "time_stamp": "start"},
    "deg_arcsec_flu_mid": {"gyro_unit": "arcsec", "accel_unit": "mm/s", "axes": "flu", "time_unit": "us",
                           "time_stamp": "mid"},
    "rates_dph_ug": {"kind": "rates", "gyro_unit": "deg/h", "accel_unit": "ug", "axes": "lbu"},
    "no_time_column": {"time_column": "none", "sample_interval_s": 0.02, "start_time_s": 0.0},
}


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_round_trip_every_format(turned, tmp_path, fmt, layout):
    keys = dict(LAYOUTS[layout])
    base = {"preset": "psins"} if fmt == "psins-mat" else {"format": fmt}
    d = description_from_dict({**base, **keys}, "test")
    path = tmp_path / f"rec.{EXT[fmt]}"
    write(turned, path, d)
    back = read(path, d)
    _same(turned, back)
    assert back.format == fmt
    assert back.metadata["note"] == "turntable test"
    assert_allclose(back.metadata["counts"], [1, 2, 3], rtol=0, atol=0)
    assert_allclose(back.metadata["site"]["latitude"], turned.metadata["site"]["latitude"], rtol=0, atol=0)
    assert_allclose(back.metadata["truth"]["gyro_bias"], turned.metadata["truth"]["gyro_bias"], rtol=0, atol=0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_with_turntable_log_and_tables(turned, tmp_path, fmt):
    if fmt == "psins-mat":
        d = description_from_dict({"preset": "psins", "gimbal_column": 7, "gimbal_unit": "deg"}, "t")
    elif fmt == "csv":
        d = description_from_dict({"format": "csv", "gyro_columns": [4, 5, 6], "accel_columns": [1, 2, 3],
                                   "time_column": 0, "gimbal_column": 8, "header": False}, "t")
    else:
        d = description_from_dict({"format": fmt, "dataset": "imu", "gyro_columns": [0, 1, 2],
                                   "accel_columns": [3, 4, 5], "time_column": 6, "gimbal_column": 7}, "t")
    path = tmp_path / f"log.{EXT[fmt]}"
    write(turned, path, d)
    back = read(path, d)
    _same(turned, back)
    assert_allclose(back.gimbal, turned.gimbal, rtol=1e-14, atol=1e-16)
    assert back.metadata["gimbal_axis"] == "z"


def test_default_layouts_from_extension(turned, tmp_path):
    for fmt, ext in EXT.items():
        path = tmp_path / f"x.{ext}"
        write(turned, path)
        back = read(path)
        assert back.format == fmt
        _same(turned, back)
    text = (tmp_path / "x.csv").read_text().splitlines()
    assert text[0].startswith("# schedopt-metadata: {")
    assert text[1] == "time_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dvel_x_mps,dvel_y_mps,dvel_z_mps"


def test_units_axes_and_stamps_against_hand_values(tmp_path):
    """A forward-right-down file of rates in deg/s and g with millisecond start stamps."""
    dt = 0.01
    lines = ["t_ms,wx,wy,wz,ax,ay,az"]
    for k in range(5):
        lines.append(f"{k * 10},1.0,2.0,3.0,0.0,0.5,-1.0")
    path = tmp_path / "frd.csv"
    path.write_text("\n".join(lines) + "\n")
    d = description_from_dict({"format": "csv", "kind": "rates", "gyro_unit": "deg/s", "accel_unit": "g",
                               "gyro_columns": ["wx", "wy", "wz"], "accel_columns": ["ax", "ay", "az"],
                               "time_column": "t_ms", "time_unit": "ms", "time_stamp": "start", "axes": "frd"}, "t")
    rec = read(path, d)
    # File x forward, y right, z down -> schedopt x right, y forward, z up.
    assert_allclose(rec.dtheta, np.tile(np.array([2.0, 1.0, -3.0]) * units.DEG * dt, (5, 1)), rtol=1e-13, atol=0)
    assert_allclose(rec.dvel, np.tile(np.array([0.5, 0.0, 1.0]) * units.G0 * dt, (5, 1)), rtol=1e-13, atol=1e-18)
    assert_allclose(rec.times, (np.arange(5) + 1) * dt, rtol=1e-13, atol=0)
    assert_allclose(rec.sample_interval, dt, rtol=1e-13, atol=0)


def test_trapezoid_rule_is_exact_for_linear_rates(tmp_path):
    """Instantaneous rates w(t) = a + b t: the trapezoid increments are the exact integrals."""
    t = np.arange(0, 101) * 0.005
    a, b = np.array([0.1, -0.2, 0.3]), np.array([2.0, 1.0, -4.0])
    w = a + b * t[:, None]
    f = 9.8 + 0.5 * t[:, None] * np.ones(3)
    np.savez(tmp_path / "r.npz", t=t, w=w, f=f)
    d = description_from_dict({"format": "npz", "kind": "rates", "integration": "trapezoid", "gyro_columns": "w",
                               "accel_columns": "f", "time_column": "t"}, "t")
    for chunk in (1000, 7, 2):       # the carried sample must join chunks seamlessly
        parts = list(iter_chunks(tmp_path / "r.npz", d, chunk_samples=chunk))
        dth = np.concatenate([p.dtheta for p in parts])
        times = np.concatenate([p.times for p in parts])
        exact = a * np.diff(t)[:, None] + 0.5 * b * np.diff(t ** 2)[:, None]
        assert_allclose(times, t[1:], rtol=0, atol=0)
        assert_allclose(dth, exact, rtol=1e-12, atol=1e-17)
        exact_v = np.repeat(9.8 * np.diff(t)[:, None] + 0.25 * np.diff(t ** 2)[:, None], 3, axis=1)
        assert_allclose(np.concatenate([p.dvel for p in parts]), exact_v, rtol=1e-12, atol=1e-17)


def test_rectangle_rule_uses_each_interval(tmp_path):
    """Mean rates over jittered intervals give increments rate * (t_k - t_{k-1})."""
    rng = np.random.default_rng(5)
    dt = 0.01
    t = np.cumsum(dt * (1 + 0.05 * rng.uniform(-1, 1, 200)))
    w = rng.normal(size=(200, 3))
    f = rng.normal(size=(200, 3))
    with h5py.File(tmp_path / "j.h5", "w") as h:
        h["time"], h["rate"], h["force"] = t, w, f
    d = description_from_dict({"format": "hdf5", "kind": "rates", "gyro_columns": "rate", "accel_columns": "force",
                               "sample_interval_s": dt}, "t")
    rec = read(tmp_path / "j.h5", d)
    steps = np.diff(t, prepend=t[0] - dt)
    assert_allclose(rec.dtheta, w * steps[:, None], rtol=1e-14, atol=0)
    assert_allclose(rec.dvel, f * steps[:, None], rtol=1e-14, atol=0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_chunks_equal_whole_read(turned, tmp_path, fmt):
    path = tmp_path / f"c.{EXT[fmt]}"
    write(turned, path)
    whole = read(path)
    parts = list(iter_chunks(path, chunk_samples=333))
    assert all(len(p) <= 333 for p in parts)
    assert [p.start for p in parts] == list(range(0, len(whole), 333))
    assert_allclose(np.concatenate([p.times for p in parts]), whole.times, rtol=0, atol=0)
    assert_allclose(np.concatenate([p.dtheta for p in parts]), whole.dtheta, rtol=0, atol=0)
    assert_allclose(np.concatenate([p.dvel for p in parts]), whole.dvel, rtol=0, atol=0)
    chunks = list(whole.chunks(1000))
    assert_allclose(np.concatenate([c.dvel for c in chunks]), whole.dvel, rtol=0, atol=0)


def _csv(tmp_path, rows, header="time_s,gx,gy,gz,ax,ay,az"):
    path = tmp_path / "bad.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


_CSV = description_from_dict({"format": "csv", "gyro_columns": ["gx", "gy", "gz"], "accel_columns": ["ax", "ay", "az"],
                              "time_column": "time_s"}, "t")


def _rows(n=20, dt=0.01):
    return [f"{(k + 1) * dt:.10g},1e-7,2e-7,3e-7,1e-5,2e-5,0.098" for k in range(n)]


def test_nan_sample_named(tmp_path):
    rows = _rows()
    rows[7] = rows[7].replace("2e-7", "nan")
    with pytest.raises(RecordingError, match=r"sample 7.*'gy' is nan") as e:
        read(_csv(tmp_path, rows), _CSV)
    assert e.value.sample == 7
    rows = _rows()
    rows[3] = rows[3].replace("0.098", "inf")
    with pytest.raises(RecordingError, match=r"sample 3.*'az' is inf"):
        read(_csv(tmp_path, rows), _CSV)


def test_time_not_increasing_gap_and_jump(tmp_path):
    rows = _rows()
    rows[5], rows[6] = rows[6], rows[5]
    with pytest.raises(RecordingError, match=r"sample 6: time does not increase"):
        read(_csv(tmp_path, rows), _CSV)
    rows = _rows()
    del rows[10:13]
    with pytest.raises(RecordingError, match=r"sample 10: time gap of 0.04 s .*about 3 samples missing"):
        read(_csv(tmp_path, rows), _CSV)
    rows = _rows()
    rows[12] = rows[12].replace("0.13,", "0.1255,")
    with pytest.raises(RecordingError, match=r"sample 12: time jumps by 0.0055 s"):
        read(_csv(tmp_path, rows), _CSV)
    # Within the tolerance (10 % of the interval) jitter is accepted.
    rows = _rows()
    rows[12] = rows[12].replace("0.13,", "0.1305,")
    assert len(read(_csv(tmp_path, rows), _CSV)) == 20


def test_declared_interval_must_match_time_column(tmp_path):
    d = _CSV.replace(sample_interval=0.02)
    with pytest.raises(RecordingError, match=r"data.sample_interval_s: given as 0.02 s but the time column "
                                             r"advances by 0.01 s"):
        read(_csv(tmp_path, _rows()), d)


def test_bad_csv_lines_and_columns_named(tmp_path):
    rows = _rows()
    rows[4] = "0.05,1e-7,2e-7"
    with pytest.raises(RecordingError, match=r"line 6: 3 fields but column 6 is needed \(truncated line\?\)"):
        read(_csv(tmp_path, rows), _CSV)
    rows = _rows()
    rows[9] = rows[9].replace("1e-5", "abc")
    with pytest.raises(RecordingError, match=r"line 11: column 'ax': 'abc' is not a number"):
        read(_csv(tmp_path, rows), _CSV)
    with pytest.raises(RecordingError, match=r"data.accel_columns: column 'ax' is not in the header"):
        read(_csv(tmp_path, _rows(), header="time_s,gx,gy,gz,bx,ay,az"), _CSV)
    with pytest.raises(RecordingError, match="holds no samples"):
        read(_csv(tmp_path, []), _CSV)
    with pytest.raises(RecordingError, match="no such file"):
        read(tmp_path / "missing.csv", _CSV)


@pytest.mark.parametrize("fmt", FORMATS)
def test_truncated_files_raise_recording_error(turned, tmp_path, fmt):
    path = tmp_path / f"t.{EXT[fmt]}"
    write(turned, path)
    data = path.read_bytes()
    for keep in (0.1, 0.5, 0.9, 0.999):
        cut = tmp_path / f"cut.{EXT[fmt]}"
        cut.write_bytes(data[:int(len(data) * keep)])
        try:
            rec = read(cut)
        except RecordingError:
            continue
        # Only a CSV cut at a line end can still be valid: a shorter recording.
        assert fmt == "csv" and len(rec) < len(turned)


def test_npz_and_hdf5_shape_and_name_errors(tmp_path):
    np.savez(tmp_path / "s.npz", time=np.arange(1, 11) * 0.01, dtheta=np.zeros((10, 2)), dvel=np.zeros((10, 3)))
    with pytest.raises(RecordingError, match=r"data.gyro_columns: 'dtheta' has shape \(10, 2\)"):
        read(tmp_path / "s.npz")
    np.savez(tmp_path / "l.npz", time=np.arange(1, 11) * 0.01, dtheta=np.zeros((9, 3)), dvel=np.zeros((10, 3)))
    with pytest.raises(RecordingError, match="arrays differ in length"):
        read(tmp_path / "l.npz")
    np.savez(tmp_path / "m.npz", time=np.arange(1, 11) * 0.01, dvel=np.zeros((10, 3)))
    with pytest.raises(RecordingError, match=r"data.gyro_columns: no array 'dtheta' in the file"):
        read(tmp_path / "m.npz")
    np.savez(tmp_path / "o.npz", time=np.arange(1, 11) * 0.01, dtheta=np.array([None] * 30).reshape(10, 3),
             dvel=np.zeros((10, 3)))
    with pytest.raises(RecordingError, match="not numbers"):
        read(tmp_path / "o.npz")
    with h5py.File(tmp_path / "m.h5", "w") as h:
        h["time"], h["dvel"] = np.arange(1, 11) * 0.01, np.zeros((10, 3))
    with pytest.raises(RecordingError, match=r"no dataset 'dtheta' in the file \(allowed: dvel, time\)"):
        read(tmp_path / "m.h5")
    d = description_from_dict({"format": "hdf5", "dataset": "imu", "gyro_columns": [0, 1, 2],
                               "accel_columns": [3, 4, 5], "time_column": 9}, "t")
    with h5py.File(tmp_path / "t.h5", "w") as h:
        h["imu"] = np.zeros((10, 7))
    with pytest.raises(RecordingError, match=r"data.time_column: column 9 but 'imu' has 7 columns"):
        read(tmp_path / "t.h5", d)


def test_npz_crc_catches_flipped_data_byte(turned, tmp_path):
    path = tmp_path / "f.npz"
    write(turned, path)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("dtheta.npy")
    # A byte in the middle of the dtheta member's data.
    pos = info.header_offset + 30 + len(info.filename) + 200 + info.file_size // 2
    data[pos] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="(?i)crc"):
        read(path)


def test_matlab_v73_file_read_through_hdf5(tmp_path):
    """A v7.3 MAT file is HDF5 with a 512-byte MATLAB header; MATLAB stores an N x 7 matrix as (7, N)."""
    rng = np.random.default_rng(2)
    n = 50
    imu = np.column_stack([rng.normal(size=(n, 6)) * 1e-4, (np.arange(n) + 1) * 0.01])
    path = tmp_path / "v73.mat"
    with h5py.File(path, "w", userblock_size=512) as h:
        h["imu"] = imu.T
    with open(path, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .".ljust(116))
    rec = read(path)
    assert_allclose(rec.dtheta, imu[:, 0:3], rtol=0, atol=0)
    assert_allclose(rec.dvel, imu[:, 3:6], rtol=0, atol=0)
    assert_allclose(rec.times, imu[:, 6], rtol=0, atol=0)


def test_writer_refuses_what_it_cannot_write(turned, tmp_path):
    d = description_from_dict({"format": "csv", "kind": "rates", "integration": "trapezoid"}, "t")
    with pytest.raises(ProblemError, match="data.integration"):
        write(turned, tmp_path / "x.csv", d)
    plain = Recording(turned.times, turned.dtheta, turned.dvel, turned.sample_interval)
    with pytest.raises(RecordingError, match="data.gimbal_column: the recording has no turntable log"):
        write(plain, tmp_path / "x.npz", schedopt_layout("npz").replace(gimbal_column="gimbal"))
    jit = Recording(turned.times + np.where(np.arange(len(turned)) == 5, 1e-4, 0.0), turned.dtheta, turned.dvel,
                    turned.sample_interval)
    with pytest.raises(ProblemError, match="not regular"):
        write(jit, tmp_path / "x.csv", schedopt_layout("csv").replace(time_column=None, sample_interval=0.02))


def test_write_is_atomic(turned, tmp_path):
    path = tmp_path / "keep.npz"
    write(turned, path)
    before = path.read_bytes()
    bad = schedopt_layout("npz").replace(gimbal_column="gimbal")
    plain = Recording(turned.times, turned.dtheta, turned.dvel, turned.sample_interval)
    with pytest.raises(RecordingError):
        write(plain, path, bad)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.npz"]


def test_recording_validates_itself():
    t = np.arange(1, 6) * 0.1
    z = np.zeros((5, 3))
    with pytest.raises(RecordingError, match=r"dtheta: expected shape \(5, 3\)"):
        Recording(t, np.zeros((5, 2)), z, 0.1)
    with pytest.raises(RecordingError, match="sample 2: time does not increase"):
        Recording(t[[0, 1, 1, 3, 4]], z, z, 0.1)
    bad = z.copy()
    bad[4, 1] = np.nan
    with pytest.raises(RecordingError, match="sample 4: column 'dvel_y' is nan"):
        Recording(t, z, bad, 0.1)
    r = Recording(t, z + 0.01, z, 0.1)
    assert_allclose(r.rates(), 0.1, rtol=1e-14, atol=0)
    assert_allclose(r.duration, 0.5, rtol=1e-14, atol=0)
    assert r.index(0.25) == 2
    assert len(r.slice(1, 3)) == 2


def test_metadata_json_lossless(turned):
    from schedopt.recording.io import metadata_json
    m = json.loads(metadata_json(turned))
    assert_allclose(m["truth"]["gyro_bias"], turned.metadata["truth"]["gyro_bias"], rtol=0, atol=0)


def test_read_reports_progress_when_asked(turned, tmp_path, capsys):
    path = tmp_path / "p.h5"
    write(turned, path)
    read(path, progress=True)
    assert "read p.h5:" in capsys.readouterr().err
    read(path)
    assert capsys.readouterr().err == ""


def test_whitespace_separated_text(tmp_path):
    path = tmp_path / "log.txt"
    rows = [f"  {(k + 1) * 0.01:.2f}\t 1e-7  2e-7\t3e-7  1e-5 2e-5   0.098" for k in range(10)]
    path.write_text("% PSINS-style text export\nt gx gy gz ax ay az\n".replace("%", "#") + "\n".join(rows) + "\n")
    d = description_from_dict({"format": "csv", "delimiter": " ", "time_column": "t",
                               "gyro_columns": ["gx", "gy", "gz"], "accel_columns": ["ax", "ay", "az"]}, "t")
    rec = read(path, d)
    assert_allclose(rec.dtheta, np.tile([1e-7, 2e-7, 3e-7], (10, 1)), rtol=1e-15, atol=0)
    assert_allclose(rec.times, (np.arange(10) + 1) * 0.01, rtol=1e-14, atol=0)
    write(rec, tmp_path / "back.txt", d)
    _same(rec, read(tmp_path / "back.txt", d))


def test_csv_digits(turned, tmp_path):
    write(turned, tmp_path / "short.csv", digits=10)
    back = read(tmp_path / "short.csv")
    _same(turned, back, rtol=6e-10)
    assert (tmp_path / "short.csv").stat().st_size < 0.75 * _size_17(turned, tmp_path)
    with pytest.raises(ValueError, match="digits"):
        write(turned, tmp_path / "x.csv", digits=18)


def _size_17(rec, tmp_path):
    write(rec, tmp_path / "long.csv")
    return (tmp_path / "long.csv").stat().st_size


@pytest.mark.parametrize("fmt", ["npz", "hdf5"])
def test_chunks_need_the_memory_of_one_chunk(tmp_path, fmt):
    """NPZ and HDF5 files are read block by block: iterating holds a few blocks, not the file."""
    import tracemalloc
    n = 1_000_000
    rng = np.random.default_rng(1)
    rec = Recording((np.arange(n) + 1) * 1e-3, rng.normal(size=(n, 3)) * 1e-7, rng.normal(size=(n, 3)) * 1e-5, 1e-3)
    path = tmp_path / f"big.{EXT[fmt]}"
    write(rec, path)
    whole = rec.times.nbytes + rec.dtheta.nbytes + rec.dvel.nbytes          # 56 MB
    del rec
    block = 16384
    tracemalloc.start()
    total = 0.0
    for chunk in iter_chunks(path, chunk_samples=block):
        total += float(chunk.dvel[:, 0].sum())
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    per_block = block * 7 * 8                                           # 0.9 MB; 2.4 MB measured
    assert peak < 8 * per_block < whole / 3


def test_unusable_site_metadata_is_a_recording_error():
    r = Recording(np.arange(1, 4) * 0.1, np.zeros((3, 3)), np.zeros((3, 3)), 0.1, "f.npz", "npz", None,
                  {"site": {"latitude": 2.0, "height": 0.0}})
    with pytest.raises(RecordingError, match="f.npz: site: the file's site is not usable"):
        r.site
