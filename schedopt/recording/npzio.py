"""NPZ files (NumPy zip archives), read member by member in blocks.

Each member is a ``.npy`` stream inside the zip file. Its header is checked against
the member's size (a truncated or inflated member is refused before any data is
read), then the rows are read block by block straight from the (stored or deflated)
stream, so a file of any length is read with the memory of one block. Reading a
member to its end checks its CRC-32, which catches flipped bytes. Object arrays are
refused (no pickles). schedopt's files hold ``time`` (N,), ``dtheta`` (N, 3),
``dvel`` (N, 3), optionally ``gimbal`` (N,), and the metadata as JSON text in
``schedopt_metadata``.
"""

import json
import zipfile

import numpy as np

from .recording import RecordingError

METADATA_MEMBER = "schedopt_metadata"


class _Member:
    """One ``.npy`` member opened as a stream of rows."""

    def __init__(self, zf, name, source):
        self.name, self.source = name, source
        info = zf.getinfo(name + ".npy")
        self._f = zf.open(info)
        version = np.lib.format.read_magic(self._f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(self._f)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(self._f)
        else:
            raise RecordingError(source, name, f"unsupported .npy version {version}", "versions 1.0 and 2.0")
        if dtype.hasobject or dtype.kind not in "fiub" or dtype.fields is not None:
            raise RecordingError(source, name, f"holds {dtype}, not numbers", "a numeric array")
        self.shape, self.dtype, self.fortran = tuple(shape), dtype, fortran
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        self.nbytes = count * dtype.itemsize
        header = self._f.tell()
        if info.file_size != header + self.nbytes:
            raise RecordingError(source, name, f"the header declares {shape} {dtype} ({self.nbytes} bytes) but the "
                                 f"member holds {info.file_size - header} bytes (truncated or corrupt file)")
        self.row_bytes = (int(np.prod(shape[1:], dtype=np.int64)) if len(shape) > 1 else 1) * dtype.itemsize
        self._whole = None
        self._pos = 0

    def rows(self, k):
        """The next ``k`` rows as float64, shape ``(k,) + shape[1:]``."""
        if self.fortran and len(self.shape) > 1:
            if self._whole is None:
                buf = self._read(self.nbytes)
                self._whole = np.frombuffer(buf, self.dtype).reshape(self.shape, order="F")
            out = self._whole[self._pos:self._pos + k]
            self._pos += out.shape[0]
            return out.astype(float)
        buf = self._read(k * self.row_bytes)
        self._pos += k
        return np.frombuffer(buf, self.dtype).reshape((k,) + self.shape[1:]).astype(float, copy=False)

    def _read(self, nbytes):
        buf = self._f.read(nbytes)
        if len(buf) != nbytes:
            raise RecordingError(self.source, self.name, f"ended after {len(buf)} of {nbytes} bytes (truncated file)")
        return buf

    def finish(self):
        """Read to the end of the stream so that zipfile checks the CRC."""
        self._f.read()

    def close(self):
        self._f.close()


class NpzSource:
    """Raw blocks of an NPZ file (see :mod:`schedopt.recording.io` for the interface).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    description : Description
        Its layout (columns or arrays, dataset, units).
    source : str
        File named in errors.
    """

    def __init__(self, path, description, source):
        d = description
        self.d, self.source = d, source
        self._zf = zipfile.ZipFile(path, "r")
        names = [n[:-4] for n in self._zf.namelist() if n.endswith(".npy")]
        self.metadata = {}
        if METADATA_MEMBER in names:
            with self._zf.open(METADATA_MEMBER + ".npy") as f:
                text = np.lib.format.read_array(f, allow_pickle=False)
            if text.dtype.kind != "U" or text.shape != ():
                raise RecordingError(source, METADATA_MEMBER, "is not a JSON text")
            try:
                self.metadata = json.loads(str(text))
            except ValueError as e:
                raise RecordingError(source, METADATA_MEMBER, f"is not valid JSON ({e})") from None
        self._members = {}

        def member(key, name):
            if name not in names:
                raise RecordingError(source, f"data.{key}", f"no array {name!r} in the file",
                                     ", ".join(n for n in names if n != METADATA_MEMBER) or "(none)")
            if name not in self._members:
                self._members[name] = _Member(self._zf, name, source)
            return self._members[name]

        self._plan = plan_columns(d, member, source)
        self.n = self._plan["n"]
        self.labels = self._plan["labels"]

    def blocks(self, size):
        """Yield ``(time, gyro, accel, gimbal)`` raw blocks of up to ``size`` rows.

        Parameters
        ----------
        size : int
            Rows (samples) per block; the last block may be shorter.

        Yields
        ------
        time : ndarray, shape (n,) or None
            Time column [file unit, ``Description.time_unit``]; None without a time column.
        gyro, accel : ndarray, shape (n, 3)
            Gyro and accelerometer columns in the file's axes [file units,
            ``Description.gyro_unit``, ``Description.accel_unit``].
        gimbal : ndarray, shape (n,) or None
            Turntable column [file unit, ``Description.gimbal_unit``]; None without one.
        """
        plan = self._plan
        done = 0
        while done < self.n:
            k = min(size, self.n - done)
            got = {m.name: m.rows(k) for m in self._members.values()}
            done += k
            if done == self.n:
                for m in self._members.values():
                    m.finish()
            yield assemble(plan, got)

    def close(self):
        """Release the file."""
        for m in self._members.values():
            m.close()
        self._zf.close()


def plan_columns(d, member, source):
    """Map a description's columns onto arrays of a file (NPZ or HDF5).

    Parameters
    ----------
    d : Description
        The file's layout.
    member : callable
        ``member(key, name)`` returns an object with ``name`` and ``shape`` for the
        array ``name`` of the file, ``key`` the description key named in errors.
    source : str
        File named in errors.

    Returns
    -------
    dict
        ``n`` samples, ``labels`` and, for each of ``gyro``, ``accel``, ``time``,
        ``gimbal``, a list of ``(array name, column index or None)`` (None for
        ``time`` and ``gimbal`` when the file has no such column).

    Raises
    ------
    RecordingError
        A missing array, a column outside the table, a wrong shape or arrays of
        different lengths.
    """
    plan = {"labels": {}}
    if d.dataset is not None:
        m = member("dataset", d.dataset)
        if len(m.shape) != 2:
            raise RecordingError(source, "data.dataset", f"{d.dataset!r} has shape {m.shape}", "a 2-D (N, k) table")
        width = m.shape[1]

        def col(key, c):
            if c >= width:
                raise RecordingError(source, f"data.{key}", f"column {c} but {d.dataset!r} has {width} columns",
                                     f"0 to {width - 1}")
            return [(m.name, int(c))]

        plan["n"] = m.shape[0]
        label = lambda c: f"{d.dataset}[:, {c}]"  # noqa: E731
        for key, cols in (("gyro", d.gyro_columns), ("accel", d.accel_columns)):
            plan[key] = sum((col(f"{key}_columns", c) for c in cols), [])
            plan["labels"][key] = tuple(label(c) for c in cols)
        for key in ("time", "gimbal"):
            c = getattr(d, f"{key}_column")
            plan[key] = None if c is None else col(f"{key}_column", c)
            plan["labels"][key] = None if c is None else label(c)
        return plan
    lengths = {}

    def vector(key, name):
        m = member(key, name)
        if len(m.shape) != 1:
            raise RecordingError(source, f"data.{key}", f"{name!r} has shape {m.shape}", "a 1-D (N,) array")
        lengths[name] = m.shape[0]
        return [(m.name, None)]

    for key, cols in (("gyro", d.gyro_columns), ("accel", d.accel_columns)):
        if isinstance(cols, str):
            m = member(f"{key}_columns", cols)
            if len(m.shape) != 2 or m.shape[1] != 3:
                raise RecordingError(source, f"data.{key}_columns", f"{cols!r} has shape {m.shape}",
                                     "an (N, 3) array")
            lengths[cols] = m.shape[0]
            plan[key] = [(m.name, 0), (m.name, 1), (m.name, 2)]
            plan["labels"][key] = tuple(f"{cols}[:, {i}]" for i in range(3))
        else:
            plan[key] = sum((vector(f"{key}_columns", c) for c in cols), [])
            plan["labels"][key] = tuple(cols)
    for key in ("time", "gimbal"):
        c = getattr(d, f"{key}_column")
        plan[key] = None if c is None else vector(f"{key}_column", c)
        plan["labels"][key] = c
    if len(set(lengths.values())) > 1:
        raise RecordingError(source, "data", f"arrays differ in length: {lengths}", "arrays of one length N")
    plan["n"] = next(iter(lengths.values()))
    return plan


def assemble(plan, got):
    """Raw ``(time, gyro, accel, gimbal)`` of one block from the arrays read for it.

    Parameters
    ----------
    plan : dict
        Column plan of :func:`plan_columns`.
    got : dict
        The block's rows of each array, by array name: shape (n,) or (n, k).

    Returns
    -------
    time : ndarray, shape (n,) or None
        Time column [file unit, ``Description.time_unit``]; None without one.
    gyro, accel : ndarray, shape (n, 3)
        Sensor columns in the file's axes [file units, ``Description.gyro_unit``,
        ``Description.accel_unit``].
    gimbal : ndarray, shape (n,) or None
        Turntable column [file unit, ``Description.gimbal_unit``]; None without one.
    """
    def pick(entries):
        cols = [got[name] if c is None else got[name][:, c] for name, c in entries]
        return cols

    def triad(entries):
        names = {name for name, _ in entries}
        if len(names) == 1:
            a = got[entries[0][0]]
            cols = [c for _, c in entries]
            # A whole (N, 3) array in x, y, z order needs no copy.
            return a if cols == [0, 1, 2] and a.shape[1] == 3 else a[:, cols]
        return np.column_stack(pick(entries))

    gyro = triad(plan["gyro"])
    accel = triad(plan["accel"])
    t = None if plan["time"] is None else pick(plan["time"])[0]
    g = None if plan["gimbal"] is None else pick(plan["gimbal"])[0]
    return t, gyro, accel, g


def write_npz(path, columns, description, metadata, compress=False):
    """Write file columns as an NPZ archive in a description's layout.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    columns : dict
        ``time``, ``gyro``, ``accel``, ``gimbal`` in the file's units.
    description : Description
        Layout: array names, or the dataset and its column indices.
    metadata : dict
        JSON-ready metadata, stored as text in ``schedopt_metadata``.
    compress : bool
        Deflate the members (smaller, slower to read).
    """
    arrays = layout_arrays(columns, description)
    if metadata:
        arrays[METADATA_MEMBER] = np.array(json.dumps(metadata))
    with open(path, "wb") as f:
        (np.savez_compressed if compress else np.savez)(f, **arrays)


def layout_arrays(columns, d):
    """Arrays to store for the columns in a description's layout (NPZ, HDF5, MAT).

    Parameters
    ----------
    columns : dict
        ``time``, ``gyro`` (N, 3), ``accel`` (N, 3), ``gimbal`` in the file's units
        (``time`` and ``gimbal`` may be None when the layout has no such column).
    d : Description
        The layout: named arrays, or one 2-D ``dataset`` addressed by column indices.

    Returns
    -------
    dict
        Array name to ndarray: with a ``dataset``, that one (N, k) table (unused columns
        zero); otherwise one array per named column, (N, 3) for a single triad name.
    """
    n = columns["gyro"].shape[0]
    if d.dataset is not None:
        placed = list(zip(d.gyro_columns, columns["gyro"].T)) + list(zip(d.accel_columns, columns["accel"].T))
        for key in ("time", "gimbal"):
            c = getattr(d, f"{key}_column")
            if c is not None:
                placed.append((c, columns[key]))
        table = np.zeros((n, max(c for c, _ in placed) + 1))
        for c, v in placed:
            table[:, c] = v
        return {d.dataset: table}
    out = {}
    for key, cols in (("gyro", d.gyro_columns), ("accel", d.accel_columns)):
        if isinstance(cols, str):
            out[cols] = np.ascontiguousarray(columns[key])
        else:
            for c, v in zip(cols, columns[key].T):
                out[c] = np.ascontiguousarray(v)
    for key in ("time", "gimbal"):
        c = getattr(d, f"{key}_column")
        if c is not None:
            out[c] = columns[key]
    return out
