"""Property-based tests: corrupted files give a valid Recording or a RecordingError, never another exception."""

import io
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import FULL
from schedopt.recording import Recording, RecordingError, iter_chunks, read, write
from test_recording_factories import synthetic

EXT = {"csv": "csv", "npz": "npz", "hdf5": "h5", "psins-mat": "mat"}
# Derandomised: the same examples every run (SCHEDOPT_FULL=1 runs ten times more).
SETTINGS = settings(max_examples=400 if FULL else 40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _valid(rec):
    """Invariants every returned Recording keeps."""
    assert isinstance(rec, Recording)
    n = len(rec)
    assert n >= 1 and rec.dtheta.shape == (n, 3) and rec.dvel.shape == (n, 3)
    assert np.all(np.isfinite(rec.times)) and np.all(np.isfinite(rec.dtheta)) and np.all(np.isfinite(rec.dvel))
    assert np.all(np.diff(rec.times) > 0)
    assert np.isfinite(rec.sample_interval) and rec.sample_interval > 0


def _read_or_error(path):
    try:
        rec = read(path)
    except RecordingError:
        return None
    _valid(rec)
    # The chunk iterator agrees with the whole read (or fails the same way).
    n = sum(len(c) for c in iter_chunks(path, chunk_samples=5))
    assert n == len(rec)
    return rec


@pytest.fixture(scope="module")
def clean_files():
    rec, _, _ = synthetic(angles_deg=(0.0, 90.0), dwells=(0.2, 0.2), rate_hz=20.0)
    small = rec.slice(len(rec) - 40, len(rec))
    small = Recording(small.times, small.dtheta, small.dvel, small.sample_interval, "s", "memory", None,
                      {"site": rec.metadata["site"]})
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for fmt, ext in EXT.items():
            p = Path(d) / f"x.{ext}"
            write(small, p)
            out[fmt] = p.read_bytes()
    return out


def _write_bytes(data, fmt):
    f = tempfile.NamedTemporaryFile(suffix="." + EXT[fmt], delete=False)
    f.write(data)
    f.close()
    return Path(f.name)


@pytest.mark.parametrize("fmt", sorted(EXT))
@SETTINGS
@given(data=st.data())
def test_truncated_or_flipped_bytes(clean_files, fmt, data):
    raw = bytearray(clean_files[fmt])
    if data.draw(st.booleans(), label="truncate"):
        raw = raw[:data.draw(st.integers(0, len(raw) - 1), label="keep")]
    flips = data.draw(st.lists(st.tuples(st.integers(0, max(0, len(raw) - 1)), st.integers(1, 255)), max_size=6),
                      label="flips")
    for pos, mask in flips:
        if raw:
            raw[pos] ^= mask
    path = _write_bytes(bytes(raw), fmt)
    try:
        _read_or_error(path)
    finally:
        path.unlink()


_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def tables(draw):
    """An IMU table with possible NaNs, dropped columns, odd shapes and bad times."""
    n = draw(st.integers(0, 12))
    width = draw(st.sampled_from([7, 7, 7, 6, 5, 8, 1]))
    base = np.column_stack([np.full((n, 6), 1e-4), (np.arange(n) + 1) * 0.01]) if n else np.zeros((0, 7))
    table = np.zeros((n, width))
    table[:, :min(width, 7)] = base[:, :min(width, 7)]
    for _ in range(draw(st.integers(0, 3))):
        if n:
            table[draw(st.integers(0, n - 1)), draw(st.integers(0, width - 1))] = draw(_FLOATS)
    if draw(st.booleans()) and n > 2:
        table = table[draw(st.permutations(range(n)))]
    shape = draw(st.sampled_from(["2d", "2d", "1d", "3d", "transposed"]))
    if shape == "1d":
        table = table.ravel()
    elif shape == "3d":
        table = table[None]
    elif shape == "transposed":
        table = table.T
    return table


def _file_from_table(fmt, table):
    buf = io.BytesIO()
    if fmt == "psins-mat":
        scipy.io.savemat(buf, {"imu": table})
    elif fmt == "npz":
        t2 = np.atleast_2d(table) if table.ndim < 3 else table
        cols = {"time": t2[..., -1] if t2.shape[-1] else t2, "dtheta": t2[..., :3], "dvel": t2[..., 3:6]}
        np.savez(buf, **cols)
    elif fmt == "hdf5":
        with h5py.File(buf, "w") as h:
            h["time"] = table[..., -1] if table.size and table.shape[-1] else table
            h["dtheta"] = table[..., :3]
            h["dvel"] = table[..., 3:6]
    else:
        t2 = np.atleast_2d(table) if table.ndim < 3 else table.reshape(-1, table.shape[-1])
        lines = ["time_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dvel_x_mps,dvel_y_mps,dvel_z_mps"]
        for row in t2:
            fields = [repr(float(v)) for v in np.roll(row, 1)]
            lines.append(",".join(fields))
        buf.write(("\n".join(lines) + "\n").encode())
    return buf.getvalue()


@pytest.mark.parametrize("fmt", sorted(EXT))
@SETTINGS
@given(table=tables())
def test_bad_tables(fmt, table):
    path = _write_bytes(_file_from_table(fmt, table), fmt)
    try:
        _read_or_error(path)
    finally:
        path.unlink()
