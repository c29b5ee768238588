"""CSV files: one sample per line, a header line of column names, ``#`` comments.

Blocks of lines are parsed by :func:`numpy.loadtxt`; only when a block fails is it
scanned line by line, to name the line and the column that is wrong. schedopt's own
files carry their metadata as JSON in a first comment line ``# schedopt-metadata: {...}``.
"""

import itertools
import json
import warnings

import numpy as np

from .recording import RecordingError

METADATA_TAG = "schedopt-metadata:"


def _sep(delimiter):
    """numpy's delimiter: a space means any run of white space."""
    return None if delimiter == " " else delimiter


def _split(line, delimiter):
    return [f.strip().strip('"').strip("'").strip() for f in line.rstrip("\r\n").split(_sep(delimiter))]


class CsvSource:
    """Raw blocks of a CSV file (see :mod:`schedopt.recording.io` for the interface).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    description : Description
        Its layout (columns, delimiter, comment, header).
    source : str
        File named in errors.
    """

    def __init__(self, path, description, source):
        d = description
        self.d, self.source = d, source
        self.n = None
        self.metadata = {}
        self._f = open(path, "r", encoding="utf-8", errors="strict", newline=None)
        self._line = 0          # lines consumed so far
        header = None
        pending = None
        for raw in self._f:
            self._line += 1
            s = raw.strip()
            if not s:
                continue
            if s.startswith(d.comment):
                body = s[len(d.comment):].strip()
                if body.startswith(METADATA_TAG):
                    try:
                        self.metadata = json.loads(body[len(METADATA_TAG):])
                    except ValueError as e:
                        raise RecordingError(source, f"line {self._line}", f"metadata is not valid JSON ({e})")
                continue
            if d.header:
                header = _split(raw, d.delimiter)
            else:
                pending = raw
            break
        if d.header and header is None:
            raise RecordingError(source, "line 1", "no header line", "a line of column names")
        self.header = header
        self._pending = pending
        self.n_fields = len(header) if header else len(_split(pending, d.delimiter)) if pending else None

        def index(key, c):
            if isinstance(c, str):
                if c not in header:
                    raise RecordingError(source, f"data.{key}", f"column {c!r} is not in the header",
                                         ", ".join(header))
                return header.index(c)
            if self.n_fields is not None and c >= self.n_fields:
                raise RecordingError(source, f"data.{key}", f"column index {c} but lines have {self.n_fields} "
                                     "fields", f"0 to {self.n_fields - 1}")
            return int(c)

        cols = [index("gyro_columns", c) for c in d.gyro_columns] + \
               [index("accel_columns", c) for c in d.accel_columns]
        self._has_time = d.time_column is not None
        self._has_gimbal = d.gimbal_column is not None
        if self._has_time:
            cols.append(index("time_column", d.time_column))
        if self._has_gimbal:
            cols.append(index("gimbal_column", d.gimbal_column))
        self._cols = cols
        name = (lambda c: header[c]) if header else (lambda c: f"field {c}")
        self.labels = {"gyro": tuple(name(c) for c in cols[0:3]), "accel": tuple(name(c) for c in cols[3:6]),
                       "time": name(cols[6]) if self._has_time else None,
                       "gimbal": name(cols[-1]) if self._has_gimbal else None}

    def blocks(self, size):
        """Yield ``(time, gyro, accel, gimbal)`` raw blocks of up to ``size`` lines.

        Parameters
        ----------
        size : int
            Lines read per block (blank and comment lines count; a block of those only
            yields nothing).

        Yields
        ------
        time : ndarray, shape (n,) or None
            Time column [file unit, ``Description.time_unit``]; None without a time column.
        gyro, accel : ndarray, shape (n, 3)
            Gyro and accelerometer columns in the file's axes [file units,
            ``Description.gyro_unit``, ``Description.accel_unit``].
        gimbal : ndarray, shape (n,) or None
            Turntable column [file unit, ``Description.gimbal_unit``]; None without one.

        Raises
        ------
        RecordingError
            A line that cannot be parsed, naming the line and the column.
        """
        d = self.d
        first = self._pending
        self._pending = None
        while True:
            lines = list(itertools.islice(self._f, size))
            if first is not None:
                lines.insert(0, first)
                line0 = self._line
                first = None
            else:
                line0 = self._line + 1
            if not lines:
                return
            self._line = line0 + len(lines) - 1
            try:
                with warnings.catch_warnings():
                    # A block of blank or comment lines only is not worth a warning.
                    warnings.filterwarnings("ignore", "loadtxt: input contained no data", UserWarning)
                    data = np.loadtxt(lines, delimiter=_sep(d.delimiter), comments=d.comment, usecols=self._cols,
                                      ndmin=2, dtype=float, encoding=None)
            except ValueError:
                self._locate(lines, line0)
                raise
            if data.shape[0] == 0:
                continue
            if data.shape[1] != len(self._cols):
                raise RecordingError(self.source, f"line {line0}", f"expected {len(self._cols)} columns, "
                                     f"read {data.shape[1]}")
            t = data[:, 6] if self._has_time else None
            gimbal = data[:, -1] if self._has_gimbal else None
            yield t, data[:, 0:3], data[:, 3:6], gimbal

    def _locate(self, lines, line0):
        """Name the first bad line of a block numpy refused (error path only)."""
        d = self.d
        need = max(self._cols) + 1
        names = dict(zip(self._cols, list(self.labels["gyro"]) + list(self.labels["accel"])
                         + [x for x in (self.labels["time"], self.labels["gimbal"]) if x is not None]))
        for k, raw in enumerate(lines):
            s = raw.strip()
            if not s or s.startswith(d.comment):
                continue
            fields = _split(raw.split(d.comment)[0], d.delimiter)
            if len(fields) < need:
                raise RecordingError(self.source, f"line {line0 + k}",
                                     f"{len(fields)} fields but column {need - 1} is needed (truncated line?)",
                                     f"at least {need} fields separated by {d.delimiter!r}")
            for c in self._cols:
                try:
                    float(fields[c])
                except ValueError:
                    raise RecordingError(self.source, f"line {line0 + k}",
                                         f"column {names[c]!r}: {fields[c]!r} is not a number", "a number") from None
        raise RecordingError(self.source, f"lines {line0}-{line0 + len(lines) - 1}", "cannot parse these lines")

    def close(self):
        """Release the file."""
        self._f.close()


def write_csv(path, columns, description, metadata, digits=17):
    """Write file columns (see :func:`schedopt.recording._convert.to_file_columns`) as CSV.

    With 17 significant digits the numbers read back to the same doubles.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    columns : dict
        ``time``, ``gyro``, ``accel``, ``gimbal`` in the file's units.
    description : Description
        Layout: column names or indices, delimiter, comment, header.
    metadata : dict
        JSON-ready metadata for the first comment line.
    digits : int
        Significant digits of each number.
    """
    d = description
    n = columns["gyro"].shape[0]
    placed = [(d.time_column, columns["time"])] if d.time_column is not None else []
    placed += list(zip(d.gyro_columns, columns["gyro"].T)) + list(zip(d.accel_columns, columns["accel"].T))
    if d.gimbal_column is not None:
        placed.append((d.gimbal_column, columns["gimbal"]))
    if all(isinstance(c, str) for c, _ in placed):
        order = [c for c, _ in placed]
        table = [v for _, v in placed]
        names = order
    else:
        width = max(int(c) for c, _ in placed) + 1
        table = [np.zeros(n)] * width
        names = [f"c{i}" for i in range(width)]
        for c, v in placed:
            table[int(c)] = v
    data = np.column_stack(table)
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        if metadata:
            f.write(f"{d.comment} {METADATA_TAG} {json.dumps(metadata)}\n")
        if d.header:
            f.write(d.delimiter.join(names) + "\n")
        row = d.delimiter.join([f"%.{int(digits)}g"] * data.shape[1]) + "\n"
        # Formatting a whole block with one % keeps the per-number work in C.
        step = 65536
        for i in range(0, n, step):
            blk = data[i:i + step]
            f.write((row * blk.shape[0]) % tuple(blk.ravel()))
