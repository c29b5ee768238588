"""HDF5 files through h5py, read in blocks of rows (HDF5 reads only the slices asked for).

schedopt's files hold the datasets ``time`` (N,), ``dtheta`` (N, 3), ``dvel`` (N, 3),
optionally ``gimbal`` (N,), and the metadata as JSON text in the root attribute
``schedopt_metadata``. Dataset names may be paths inside groups (``imu/gyro``).
"""

import json

import numpy as np

from .npzio import assemble, layout_arrays, plan_columns
from .recording import RecordingError

METADATA_ATTR = "schedopt_metadata"


class _Dataset:
    def __init__(self, dset, name):
        self.dset, self.name, self.shape = dset, name, tuple(dset.shape)
        self.pos = 0

    def rows(self, k):
        out = np.asarray(self.dset[self.pos:self.pos + k], dtype=float)
        self.pos += k
        return out


class Hdf5Source:
    """Raw blocks of an HDF5 file (see :mod:`schedopt.recording.io` for the interface).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    description : Description
        Its layout (columns or arrays, dataset, units).
    source : str
        File named in errors.
    transposed : bool
        Tables are stored one sample per column (MATLAB v7.3 MAT files).
    """

    def __init__(self, path, description, source, transposed=False):
        import h5py
        self.d, self.source = description, source
        self._h = h5py.File(path, "r")
        self.transposed = transposed
        self.metadata = {}
        if METADATA_ATTR in self._h.attrs:
            text = self._h.attrs[METADATA_ATTR]
            if isinstance(text, bytes):
                text = text.decode("utf-8")
            try:
                self.metadata = json.loads(str(text))
            except ValueError as e:
                raise RecordingError(source, METADATA_ATTR, f"is not valid JSON ({e})") from None
        self._sets = {}

        def member(key, name):
            obj = self._h.get(name)
            if obj is None or not isinstance(obj, h5py.Dataset):
                found = []
                self._h.visititems(lambda n, o: found.append(n) if isinstance(o, h5py.Dataset) else None)
                raise RecordingError(source, f"data.{key}", f"no dataset {name!r} in the file",
                                     ", ".join(found[:20]) or "(none)")
            if obj.dtype.kind not in "fiub" or obj.dtype.fields is not None:
                raise RecordingError(source, f"data.{key}", f"{name!r} holds {obj.dtype}, not numbers",
                                     "a numeric dataset")
            if name not in self._sets:
                ds = _TransposedDataset(obj, name) if transposed else _Dataset(obj, name)
                self._sets[name] = ds
            return self._sets[name]

        self._plan = plan_columns(description, member, source)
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
        done = 0
        while done < self.n:
            k = min(size, self.n - done)
            got = {s.name: s.rows(k) for s in self._sets.values()}
            done += k
            yield assemble(self._plan, got)

    def close(self):
        """Release the file."""
        self._h.close()


class _TransposedDataset(_Dataset):
    """A dataset stored (k, N) or (N,) as MATLAB writes column-major arrays."""

    def __init__(self, dset, name):
        super().__init__(dset, name)
        self.shape = tuple(reversed(dset.shape))

    def rows(self, k):
        if len(self.shape) == 1:
            return super().rows(k)
        out = np.asarray(self.dset[:, self.pos:self.pos + k], dtype=float).T
        self.pos += k
        return out


def write_hdf5(path, columns, description, metadata):
    """Write file columns as HDF5 datasets in a description's layout.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    columns : dict
        ``time``, ``gyro``, ``accel``, ``gimbal`` in the file's units.
    description : Description
        Layout: array names, or the dataset and its column indices.
    metadata : dict
        JSON-ready metadata, stored as the root attribute ``schedopt_metadata``.
    """
    import h5py
    with h5py.File(path, "w") as h:
        for name, arr in layout_arrays(columns, description).items():
            h.create_dataset(name, data=arr)
        if metadata:
            h.attrs[METADATA_ATTR] = json.dumps(metadata)
