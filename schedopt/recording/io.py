"""Read and write recorded IMU data in the four formats, whole or chunk by chunk.

Every reader is a *source* with ``n`` (samples, or None when unknown before the end),
``labels`` (column names for messages), ``metadata`` and ``blocks(size)`` yielding raw
``(time, gyro, accel, gimbal)`` blocks in the file's units and axes;
:class:`schedopt.recording._convert.Converter` checks and converts them. Whatever a
file library raises on a damaged file (zip, HDF5, MAT, text decoding) becomes a
:class:`RecordingError` naming the file, so a reader either returns a valid
:class:`Recording` or raises that one error.

Memory: NPZ and HDF5 files are read block by block (a block of :data:`CHUNK` samples
at a time) and CSV files block of lines by block, so :func:`iter_chunks` needs the
memory of one block; :func:`read` fills preallocated arrays when the length is known
(NPZ, HDF5, MAT). MAT files (version 5/7, compressed) are loaded whole by SciPy.
"""

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .. import _interrupt
from .._io import _umask, jsonable
from .._progress import Progress
from ..problem import ProblemError
from ._convert import Converter, to_file_columns
from .csvio import CsvSource, write_csv
from .description import Description, default_description
from .hdf5io import Hdf5Source, write_hdf5
from .npzio import NpzSource, write_npz
from .psins import MatSource, write_mat
from .recording import Chunk, Recording, RecordingError

#: Samples per block read from a file.
CHUNK = 1 << 18

_SOURCES = {"csv": CsvSource, "npz": NpzSource, "hdf5": Hdf5Source, "psins-mat": MatSource}


def _describe(path, description):
    if description is None:
        return default_description(path)
    if not isinstance(description, Description):
        raise TypeError(f"description must be a Description, got {type(description).__name__}")
    return description


def _library_error(source, fmt, exc):
    if isinstance(exc, FileNotFoundError):
        return RecordingError(source, "file", "no such file")
    if isinstance(exc, IsADirectoryError):
        return RecordingError(source, "file", "is a directory, not a file")
    if isinstance(exc, MemoryError):
        return RecordingError(source, "file", "declares more data than fits in memory (corrupt file?)")
    if isinstance(exc, UnicodeDecodeError):
        return RecordingError(source, "file", f"is not UTF-8 text at byte {exc.start} (binary or corrupt file?)",
                              "a text file")
    text = str(exc) or type(exc).__name__
    return RecordingError(source, "file", f"cannot be read as {fmt}: {text} (truncated or corrupt file?)",
                          f"a valid {fmt} file")


@contextlib.contextmanager
def _guard(source, fmt):
    """Turn a file library's exception into RecordingError (ours pass unchanged)."""
    try:
        yield
    except ProblemError:
        raise
    except Exception as exc:  # any library exception on a damaged file: see the module docstring
        raise _library_error(source, fmt, exc) from exc


def _open(path, d, source):
    with _guard(source, d.format):
        return _SOURCES[d.format](path, d, source)


def _arrays(obj):
    """JSON metadata back to arrays: every list of numbers (any depth) becomes an ndarray."""
    if isinstance(obj, dict):
        return {k: _arrays(v) for k, v in obj.items()}
    if isinstance(obj, list):
        try:
            a = np.array(obj, dtype=float)
        except (TypeError, ValueError):
            return [_arrays(v) for v in obj]
        return a if a.size else obj
    return obj


def iter_chunks(path, description=None, chunk_samples=CHUNK, source=None):
    """Iterate over a recorded file in chunks of samples, checked and converted.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    description : Description, optional
        Its layout (default: from the extension, see
        :func:`schedopt.recording.description.default_description`).
    chunk_samples : int
        Samples per chunk (the last may be shorter).
    source : str, optional
        Name in errors (default ``str(path)``).

    Yields
    ------
    Chunk
        SI, schedopt IMU frame. Each chunk continues the checks of the ones before
        (time steps across chunk edges, the trapezoid rule's carried sample).

    Raises
    ------
    RecordingError
        Unreadable or inconsistent data, naming the sample, line or column.
    """
    d = _describe(path, description)
    source = str(path) if source is None else source
    src = _open(path, d, source)
    try:
        conv = Converter(d, source, src.labels)
        with _guard(source, d.format):
            blocks = src.blocks(int(chunk_samples))
            for raw in blocks:
                _interrupt.check()
                chunk = conv.convert(*raw)
                if chunk is not None:
                    yield chunk
        if conv.count == 0:
            raise RecordingError(source, "file", "holds no samples", "at least 1 sample")
    finally:
        with contextlib.suppress(Exception):
            src.close()


def read(path, description=None, source=None, progress=False):
    """Read a recorded IMU file into one :class:`Recording` (SI, schedopt IMU frame).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    description : Description, optional
        Its layout (default: from the extension; ``.mat`` files use the PSINS preset).
    source : str, optional
        Name in errors (default ``str(path)``).
    progress : bool or None
        Progress on stderr (:class:`schedopt._progress.Progress`: None automatic,
        True always, False never).

    Returns
    -------
    Recording
        All samples, with the file's metadata (JSON lists turned back into arrays).

    Raises
    ------
    RecordingError
        Unreadable, truncated or inconsistent data: the message names the file, the
        sample, line or column and what was expected.
    """
    d = _describe(path, description)
    source = str(path) if source is None else source
    src = _open(path, d, source)
    try:
        conv = Converter(d, source, src.labels)
        n = src.n
        parts = []
        times = dth = dv = gim = None
        if n is not None:
            times, dth, dv = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
            gim = np.empty(n) if d.gimbal_column is not None else None
        with _guard(source, d.format), Progress(n, f"read {Path(source).name}", progress, "sample") as bar:
            for raw in src.blocks(CHUNK):
                _interrupt.check()
                c = conv.convert(*raw)
                if c is None:
                    continue
                bar.update(len(c))
                if n is None:
                    parts.append(c)
                    continue
                s = slice(c.start, c.start + len(c))
                times[s], dth[s], dv[s] = c.times, c.dtheta, c.dvel
                if gim is not None:
                    gim[s] = c.gimbal
        count = conv.count
        if count == 0:
            raise RecordingError(source, "file", "holds no samples", "at least 1 sample")
        if n is None:
            times = np.concatenate([c.times for c in parts])
            dth = np.concatenate([c.dtheta for c in parts])
            dv = np.concatenate([c.dvel for c in parts])
            gim = np.concatenate([c.gimbal for c in parts]) if d.gimbal_column is not None else None
        elif count < n:
            times, dth, dv = times[:count], dth[:count], dv[:count]
            gim = None if gim is None else gim[:count]
        meta = _arrays(src.metadata) if src.metadata else {}
    finally:
        with contextlib.suppress(Exception):
            src.close()
    if gim is not None:
        meta.setdefault("gimbal_axis", d.gimbal_axis)
    return Recording(times, dth, dv, conv.dt, source, d.format, gim, meta)


@contextlib.contextmanager
def _atomic(path):
    """A temporary path beside ``path``, renamed onto it when the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        # mkstemp creates 0600; recordings are for colleagues too, so honour the umask.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write(recording, path, description=None, compress=False, digits=17):
    """Write a recording in a description's layout (atomically: temporary file, rename).

    Reading the file back with the same description gives the same recording to
    rounding (CSV numbers carry 17 significant digits; the binary formats are exact
    up to the unit conversions).

    Parameters
    ----------
    recording : Recording
        The data to write.
    path : str or os.PathLike
        Output file.
    description : Description, optional
        Layout (default: schedopt's layout for the extension, PSINS for ``.mat``).
        Rates are written as interval means (``integration = "rectangle"``).
    compress : bool
        NPZ only: deflate the members.
    digits : int
        CSV only: significant digits of each number (17, the default, reads back to the
        same doubles; 10, as IMU loggers write, gives files a third smaller that parse
        about 2.5 times faster, exact to 5e-10 relative).

    Raises
    ------
    schedopt.problem.ProblemError
        The description cannot be written (trapezoid rates, a turntable column the
        recording does not have).
    ValueError
        ``digits`` is not an integer from 1 to 17.
    """
    d = _describe(path, description)
    if isinstance(digits, bool) or not isinstance(digits, int) or not 1 <= digits <= 17:
        raise ValueError(f"digits must be an integer from 1 to 17, got {digits!r}")
    if d.integration != "rectangle":
        raise ProblemError(str(path), "data.integration", "rates are written as interval means", "rectangle")
    if d.time_column is None and np.any(np.abs(recording.intervals() / recording.sample_interval - 1) > 1e-9):
        raise ProblemError(str(path), "data.time_column", "the recording's samples are not regular; a file "
                           "without a time column cannot hold them", "a time column")
    if d.time_column is None and abs(d.sample_interval / recording.sample_interval - 1) > 1e-9:
        raise ProblemError(str(path), "data.sample_interval_s", f"{d.sample_interval:g} s but the recording's "
                           f"samples are {recording.sample_interval:g} s", f"{recording.sample_interval:g}")
    columns = to_file_columns(recording, d)
    meta = dict(recording.metadata)
    if recording.gimbal is not None and d.gimbal_column is None:
        meta.pop("gimbal_axis", None)
    plain = jsonable(meta)
    with _atomic(path) as tmp:
        if d.format == "csv":
            write_csv(tmp, columns, d, plain, digits)
        elif d.format == "npz":
            write_npz(tmp, columns, d, plain, compress)
        elif d.format == "hdf5":
            write_hdf5(tmp, columns, d, plain)
        else:
            write_mat(tmp, columns, d, meta, plain)


def metadata_json(recording):
    """The recording's metadata as JSON text (arrays as lists, non-finite numbers as null).

    Parameters
    ----------
    recording : Recording
        Its ``metadata`` is serialised.

    Returns
    -------
    str
        JSON text of ``recording.metadata``.
    """
    return json.dumps(jsonable(recording.metadata))


__all__ = ["CHUNK", "Chunk", "iter_chunks", "read", "write", "metadata_json"]
