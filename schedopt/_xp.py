"""A small array namespace so that one expression serves NumPy and CasADi.

Model code takes ``xp`` (:data:`NP` or :data:`CA`) and builds matrices only with
the functions here; the same physics then evaluates numerically and symbolically.
"""

import numpy as np


class _Numpy:
    """NumPy namespace; entries and blocks may carry leading batch dimensions."""

    name = "numpy"

    @staticmethod
    def zeros(n, m):
        return np.zeros((n, m))

    @staticmethod
    def eye(n):
        return np.eye(n)

    @staticmethod
    def block(rows):
        rows = [[np.asarray(b, dtype=float) for b in r] for r in rows]
        batch = np.broadcast_shapes(*[b.shape[:-2] for r in rows for b in r])
        width = sum(b.shape[-1] for b in rows[0])
        for k, r in enumerate(rows):
            if sum(b.shape[-1] for b in r) != width or len({b.shape[-2] for b in r}) != 1:
                raise ValueError(f"block row {k}: heights {[b.shape[-2] for b in r]} and widths "
                                 f"{[b.shape[-1] for b in r]} do not make a row {width} wide")
        # One zeroed buffer filled block by block (assignment broadcasts in place), the
        # constant zero blocks skipped, where broadcasting and concatenating every block
        # costs three times as much.
        out = np.zeros(batch + (sum(r[0].shape[-2] for r in rows), width))
        top = 0
        for r in rows:
            height, left = r[0].shape[-2], 0
            for b in r:
                if b.ndim > 2 or b.any():
                    out[..., top:top + height, left:left + b.shape[-1]] = b
                left += b.shape[-1]
            top += height
        return out

    @staticmethod
    def matrix(rows):
        shape = (len(rows), len(rows[0]))
        items = [e for r in rows for e in r]
        if all(isinstance(e, (float, int)) for e in items):
            return np.array(items, dtype=float).reshape(shape)
        # One buffer filled entry by entry: assignment broadcasts in place, where
        # converting, broadcasting and stacking every entry cost four times as much
        # (this builds every rotation matrix of the analysis core's grids).
        batch = np.broadcast_shapes(*[np.shape(e) for e in items])
        flat = np.empty(batch + (len(items),))
        for i, e in enumerate(items):
            flat[..., i] = e
        return flat.reshape(batch + shape)

    @staticmethod
    def diag(v):
        items = [np.asarray(e, dtype=float) for e in v]
        batch = np.broadcast_shapes(*[e.shape for e in items])
        out = np.zeros(batch + (len(items), len(items)))
        for i, e in enumerate(items):
            out[..., i, i] = e
        return out

    @staticmethod
    def transpose(a):
        return np.swapaxes(np.asarray(a), -1, -2)

    @staticmethod
    def solve(a, b):
        return np.linalg.solve(a, b)

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)
    log = staticmethod(np.log)

    @staticmethod
    def entry(a, i, j):
        return a[..., i, j]

    @staticmethod
    def sub(a, rows, cols):
        return a[..., rows, cols]


class _Casadi:
    name = "casadi"

    def __init__(self):
        import casadi as ca
        self.ca = ca

    def zeros(self, n, m):
        return self.ca.DM.zeros(n, m)

    def eye(self, n):
        return self.ca.DM.eye(n)

    def block(self, rows):
        return self.ca.vertcat(*[self.ca.horzcat(*r) for r in rows])

    def matrix(self, rows):
        return self.ca.vertcat(*[self.ca.horzcat(*r) for r in rows])

    def diag(self, v):
        return self.ca.diag(self.ca.vertcat(*v) if isinstance(v, (list, tuple)) else v)

    def transpose(self, a):
        return a.T

    def solve(self, a, b):
        return self.ca.solve(a, b)

    def sin(self, x):
        return self.ca.sin(x)

    def cos(self, x):
        return self.ca.cos(x)

    def sqrt(self, x):
        return self.ca.sqrt(x)

    def log(self, x):
        return self.ca.log(x)

    @staticmethod
    def entry(a, i, j):
        return a[i, j]

    @staticmethod
    def sub(a, rows, cols):
        return a[rows, cols]


NP = _Numpy()
_CA = None


def casadi_namespace():
    """The CasADi namespace (imports casadi on first use)."""
    global _CA
    if _CA is None:
        _CA = _Casadi()
    return _CA


def rot(axis, angle, xp=NP):
    """Elementary counter-clockwise rotation (3, 3) about ``axis`` in namespace ``xp``."""
    c, s = xp.cos(angle), xp.sin(angle)
    if axis == "z":
        return xp.matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    if axis == "x":
        return xp.matrix([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return xp.matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    raise ValueError(f"unknown axis {axis!r}")


def skew(v, xp=NP):
    """Cross-product matrix of a 3-sequence in namespace ``xp``."""
    x, y, z = v[0], v[1], v[2]
    return xp.matrix([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def mat_bs(gimbal, xp=NP):
    """``C_s^b = Rz(a_z) Rx(a_x) Ry(a_y)`` from a 3-sequence of gimbal angles [rad].

    With :data:`NP` the angles may be arrays; the result is then (..., 3, 3).
    """
    return rot("z", gimbal[0], xp) @ rot("x", gimbal[1], xp) @ rot("y", gimbal[2], xp)


def rate_bs_s(gimbal, gimbal_rate, xp=NP):
    """Rate of s relative to b resolved in s [rad/s], a (3, 1) column (``(..., 3, 1)`` batched).

    ``w = Ry(-a_y) Rx(-a_x) [0, 0, dz] + Ry(-a_y) [dx, 0, 0] + [0, dy, 0]`` for gimbal
    angles ``(a_z, a_x, a_y)`` [rad] and rates ``(dz, dx, dy)`` [rad/s].
    """
    ry_t = rot("y", -gimbal[2], xp)
    dz, dx, dy = gimbal_rate[0], gimbal_rate[1], gimbal_rate[2]
    return ry_t @ (rot("x", -gimbal[1], xp) @ xp.matrix([[0], [0], [dz]])) \
        + ry_t @ xp.matrix([[dx], [0], [0]]) + xp.matrix([[0], [dy], [0]])
