"""PSINS MAT files and the PSINS conventions, converted at this boundary.

PSINS (Yan Gongmin's MATLAB toolbox) keeps IMU data as ``imu = [dtheta_x dtheta_y
dtheta_z dv_x dv_y dv_z t]`` [rad, m/s, s], time at the end of each interval, in a
right-forward-up IMU frame (schedopt's), and trajectories as ``avp = [pitch roll yaw
vE vN vU lat lon h t]``. Its Euler angles differ from schedopt's in one point: the
rotation order is the same (``C_b^n = Rz(yaw) Rx(pitch) Ry(roll)``) but **yaw is
counter-clockwise from north**, so schedopt's heading (clockwise) is ``-yaw`` modulo
360 deg. PSINS's small-angle attitude error (``qq2phi``) is the rotation vector of
``C_true C_computed^T``, which is schedopt's ``phi`` (:func:`schedopt.rotation.small_angle_from_mat`).

MAT files of version 5/7 are read with :func:`scipy.io.loadmat`; version 7.3 files
(HDF5 inside) are read through h5py, data table only. The variables ``truth`` (a
struct, as in the turntable recordings of ``tests/data/psins``) and ``avp`` become the
metadata described in :class:`schedopt.recording.Recording`.
"""

import json

import numpy as np

from .. import units
from ..rotation import mat_from_euler
from .npzio import layout_arrays
from .recording import RecordingError

METADATA_VAR = "schedopt_metadata"
_V73 = b"MATLAB 7.3"

#: truth-struct fields converted to SI: name -> (metadata key, factor, kind).
_TRUTH_FIELDS = {
    "index_angles_deg": ("index_angles", units.DEG, "vector"),
    "dwells_s": ("dwells", 1.0, "vector"),
    "turn_s": ("turn_time", 1.0, "scalar"),
    "static_leadin_s": ("lead_in", 1.0, "scalar"),
    "gyro_bias_dph": ("gyro_bias", units.DPH, "vector"),
    "accel_bias_ug": ("accel_bias", units.UG, "vector"),
    "arw_dpsh": ("arw", units.DPSH, "scalar"),
    "vrw_ugpshz": ("vrw", units.UGPSHZ, "scalar"),
    "sample_interval_s": ("sample_interval", 1.0, "scalar"),
}


def euler_from_psins(att):
    """schedopt Euler angles from PSINS ``[pitch roll yaw]``.

    Parameters
    ----------
    att : array_like, shape (..., 3)
        Pitch, roll, yaw (counter-clockwise from north) [rad].

    Returns
    -------
    ndarray, shape (..., 3)
        Pitch, roll, heading (clockwise from north, in [0, 2 pi)) [rad].
    """
    a = np.array(att, dtype=float)
    a[..., 2] = np.mod(-a[..., 2], 2 * np.pi)
    return a


def euler_to_psins(euler):
    """PSINS ``[pitch roll yaw]`` (yaw in (-pi, pi]) from schedopt pitch, roll, heading [rad].

    Parameters
    ----------
    euler : array_like, shape (..., 3)
        Pitch, roll, heading [rad].

    Returns
    -------
    ndarray, shape (..., 3)
        Pitch, roll, yaw (counter-clockwise from north) [rad].
    """
    a = np.array(euler, dtype=float)
    yaw = np.mod(-a[..., 2] + np.pi, 2 * np.pi) - np.pi
    a[..., 2] = np.where(yaw == -np.pi, np.pi, yaw)
    return a


def _attitude(e):
    e = np.asarray(e, dtype=float)
    return {"pitch": float(e[0]), "roll": float(e[1]), "heading": float(e[2])}


def _plain(v):
    """A MAT value as JSON-ready Python data (numbers, lists, strings, dicts)."""
    if hasattr(v, "_fieldnames"):
        return {k: _plain(getattr(v, k)) for k in v._fieldnames}
    if isinstance(v, np.ndarray):
        if v.dtype.kind in "fiub":
            return v.astype(float).tolist()
        if v.dtype.kind == "U":
            return str(v) if v.shape == () else v.tolist()
        return [_plain(x) for x in v.ravel()]
    if isinstance(v, (np.floating, np.integer, float, int)):
        return float(v)
    if isinstance(v, (str, bytes)):
        return v.decode() if isinstance(v, bytes) else v
    return repr(v)


def metadata_from_psins(truth=None, avp=None, euler="psins"):
    """Metadata (SI, schedopt conventions) from a PSINS ``truth`` struct and ``avp`` table.

    Parameters
    ----------
    truth : dict, optional
        The struct's fields in the file's units (``latitude_deg``,
        ``att0_pitch_roll_yaw_deg``, ``gyro_bias_dph``, ...; see ``tests/data/psins/README.md``).
    avp : ndarray, shape (M, 10), optional
        ``[pitch roll yaw vE vN vU lat lon h t]`` [rad, m/s, rad, m, s].
    euler : str
        ``"psins"`` (yaw counter-clockwise) or ``"schedopt"`` (the angles are already
        pitch, roll, heading).

    Returns
    -------
    dict
        ``site``, ``truth``, ``attitude``, ``reference_result`` and ``psins`` (the raw
        struct, to write it back), as far as the inputs tell them.
    """
    conv = euler_from_psins if euler == "psins" else (lambda a: np.array(a, dtype=float))
    out = {}
    if avp is not None:
        avp = np.atleast_2d(np.asarray(avp, dtype=float))
        if avp.shape[1] >= 10 and avp.shape[0] >= 1 and np.all(np.isfinite(avp[:, [0, 1, 2, 6, 7, 8, 9]])):
            out["attitude"] = {"times": avp[:, 9].copy(), "euler": conv(avp[:, 0:3])}
            out["site"] = {"latitude": float(avp[0, 6]), "longitude": float(avp[0, 7]), "height": float(avp[0, 8])}
    if truth:
        t = {}
        if "latitude_deg" in truth:
            out["site"] = {"latitude": float(truth["latitude_deg"]) * units.DEG,
                           "longitude": float(truth.get("longitude_deg", 0.0)) * units.DEG,
                           "height": float(truth.get("height_m", 0.0))}
        for key, name in (("att0_pitch_roll_yaw_deg", "initial_attitude"),
                          ("final_pitch_roll_yaw_deg", "final_attitude")):
            if key in truth:
                e = conv(np.asarray(truth[key], dtype=float) * units.DEG)
                t[name] = _attitude(e)
                if name == "initial_attitude":
                    t["mat_nb"] = mat_from_euler(e[0], e[1], e[2])
        for key, (name, factor, kind) in _TRUTH_FIELDS.items():
            if key in truth:
                v = np.asarray(truth[key], dtype=float) * factor
                t[name] = np.atleast_1d(v) if kind == "vector" else float(v)
        if t:
            out["truth"] = t
        ref = {}
        if "psins_final_pitch_roll_yaw_deg" in truth:
            ref["final_attitude"] = _attitude(conv(np.asarray(truth["psins_final_pitch_roll_yaw_deg"]) * units.DEG))
        if "psins_final_error_arcsec" in truth:
            ref["error"] = np.asarray(truth["psins_final_error_arcsec"], dtype=float) * units.ARCSEC
        if "psins_kf_sigma_arcsec" in truth:
            ref["sigma"] = np.asarray(truth["psins_kf_sigma_arcsec"], dtype=float) * units.ARCSEC
        if ref:
            ref["name"] = "PSINS coarse alignment (alignsb) + 12-state Kalman fine alignment (alignvn)"
            out["reference_result"] = ref
        out["psins"] = {"truth": {k: _plain(v) for k, v in truth.items()}}
    return out


class MatSource:
    """Raw blocks of a MAT file (see :mod:`schedopt.recording.io` for the interface).

    Parameters
    ----------
    path : str or os.PathLike
        The MAT file (version 5/7, or 7.3 read through h5py).
    description : Description
        Its layout (dataset, column indices, units, Euler convention).
    source : str
        File named in errors.
    """

    def __init__(self, path, description, source):
        d = description
        self.d, self.source = d, source
        self._h5 = None
        with open(path, "rb") as f:
            head = f.read(128)
        if _V73 in head:
            from .hdf5io import Hdf5Source
            self._h5 = Hdf5Source(path, d, source, transposed=True)
            self.n, self.labels, self.metadata = self._h5.n, self._h5.labels, self._h5.metadata
            return
        import scipy.io
        m = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
        if d.dataset not in m:
            found = [k for k in m if not k.startswith("__")]
            raise RecordingError(source, "data.dataset", f"no variable {d.dataset!r} in the file",
                                 ", ".join(found) or "(none)")
        table = m[d.dataset]
        if not isinstance(table, np.ndarray) or table.dtype.kind not in "fiub":
            raise RecordingError(source, "data.dataset", f"{d.dataset!r} is not a numeric matrix", "an N x k matrix")
        table = np.atleast_2d(table)
        if table.ndim != 2:
            raise RecordingError(source, "data.dataset", f"{d.dataset!r} has shape {table.shape}", "an N x k matrix")
        width = table.shape[1]
        cols = list(d.gyro_columns) + list(d.accel_columns)
        keys = ["gyro_columns"] * 3 + ["accel_columns"] * 3
        for key in ("time_column", "gimbal_column"):
            c = getattr(d, key)
            if c is not None:
                cols.append(c)
                keys.append(key)
        for key, c in zip(keys, cols):
            if c >= width:
                raise RecordingError(source, f"data.{key}", f"column {c} but {d.dataset!r} has {width} columns",
                                     f"0 to {width - 1}")
        self._table = table
        self.n = table.shape[0]
        label = lambda c: f"{d.dataset}(:, {c + 1})"  # noqa: E731  (MATLAB's 1-based columns)
        self.labels = {"gyro": tuple(label(c) for c in d.gyro_columns),
                       "accel": tuple(label(c) for c in d.accel_columns),
                       "time": None if d.time_column is None else label(d.time_column),
                       "gimbal": None if d.gimbal_column is None else label(d.gimbal_column)}
        if METADATA_VAR in m:
            try:
                self.metadata = json.loads(str(m[METADATA_VAR]))
            except ValueError as e:
                raise RecordingError(source, METADATA_VAR, f"is not valid JSON ({e})") from None
        else:
            truth = m.get("truth")
            truth = {k: getattr(truth, k) for k in truth._fieldnames} if hasattr(truth, "_fieldnames") else None
            avp = m.get("avp")
            avp = avp if isinstance(avp, np.ndarray) and avp.dtype.kind in "fi" else None
            self.metadata = metadata_from_psins(truth, avp, d.euler)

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
        if self._h5 is not None:
            yield from self._h5.blocks(size)
            return
        d, tab = self.d, self._table
        for i in range(0, self.n, size):
            blk = tab[i:i + size]
            t = None if d.time_column is None else blk[:, d.time_column]
            g = None if d.gimbal_column is None else blk[:, d.gimbal_column]
            yield t, blk[:, list(d.gyro_columns)], blk[:, list(d.accel_columns)], g

    def close(self):
        """Release the file."""
        if self._h5 is not None:
            self._h5.close()
        self._table = None


def write_mat(path, columns, description, metadata, plain_metadata):
    """Write a PSINS-style MAT file (version 5, compressed).

    ``imu`` (or the description's dataset) holds the columns; with attitude and site
    metadata an ``avp`` table is added in the description's Euler convention, and a
    PSINS ``truth`` struct read earlier is written back. The full metadata is kept as
    JSON text in ``schedopt_metadata``.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    columns : dict
        ``time``, ``gyro``, ``accel``, ``gimbal`` in the file's units.
    description : Description
        Layout (dataset, columns) and the Euler convention of the ``avp`` table.
    metadata : dict
        The recording's metadata (arrays allowed).
    plain_metadata : dict
        The same, JSON-ready.
    """
    import scipy.io
    out = dict(layout_arrays(columns, description))
    att, site = metadata.get("attitude"), metadata.get("site")
    if att and site:
        e = np.asarray(att["euler"], dtype=float)
        e = euler_to_psins(e) if description.euler == "psins" else e
        t = np.asarray(att["times"], dtype=float)
        m = t.shape[0]
        out["avp"] = np.column_stack([e, np.zeros((m, 3)), np.full(m, site["latitude"]),
                                      np.full(m, site.get("longitude", 0.0)), np.full(m, site.get("height", 0.0)), t])
    raw = metadata.get("psins", {}).get("truth")
    if raw:
        out["truth"] = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in raw.items()}
    if plain_metadata:
        out[METADATA_VAR] = json.dumps(plain_metadata)
    with open(path, "wb") as f:
        scipy.io.savemat(f, out, do_compression=True, format="5", oned_as="column")
