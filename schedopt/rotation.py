"""Rotations: elementary DCMs, Euler angles, quaternions, rotation vectors.

All functions accept leading batch dimensions. Quaternions are scalar-first,
Hamilton product, and represent the same rotation as the DCM they belong to:
``q_ab`` rotates frame ``a`` into frame ``b`` such that ``v_a = q_ab * v_b * q_ab^-1``.
See the package docstring for the Euler convention (n = ENU, b = right-forward-up,
heading clockwise from north).
"""

import numpy as np


def skew(v):
    """Cross-product matrix ``[v x]``, shape ``(..., 3, 3)``, of ``v`` (..., 3).

    Parameters
    ----------
    v : array_like, shape (..., 3)
        Vector(s) ``v`` [any unit].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Skew-symmetric ``[v x]`` with ``[v x] @ u == cross(v, u)`` [unit of ``v``].
    """
    v = np.asarray(v, dtype=float)
    o = np.zeros(v.shape[:-1])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([o, -z, y], -1),
                     np.stack([z, o, -x], -1),
                     np.stack([-y, x, o], -1)], -2)


def _elementary(angle, i, j):
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(angle.shape + (3, 3))
    k = 3 - i - j
    m[..., k, k] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def rot_x(angle):
    """Counter-clockwise rotation about x by ``angle`` [rad], shape (..., 3, 3).

    Parameters
    ----------
    angle : float or array_like, shape (...)
        Rotation angle [rad], positive counter-clockwise (right-handed).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``Rx(angle)`` (package docstring, rotation sense) [-].
    """
    return _elementary(angle, 1, 2)


def rot_y(angle):
    """Counter-clockwise rotation about y by ``angle`` [rad], shape (..., 3, 3).

    Parameters
    ----------
    angle : float or array_like, shape (...)
        Rotation angle [rad], positive counter-clockwise (right-handed).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``Ry(angle)`` (package docstring, rotation sense) [-].
    """
    return _elementary(angle, 2, 0)


def rot_z(angle):
    """Counter-clockwise rotation about z by ``angle`` [rad], shape (..., 3, 3).

    Parameters
    ----------
    angle : float or array_like, shape (...)
        Rotation angle [rad], positive counter-clockwise (right-handed).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``Rz(angle)`` (package docstring, rotation sense) [-].
    """
    return _elementary(angle, 0, 1)


def mat_from_euler(pitch, roll, heading):
    """Attitude matrix ``mat_nb`` from pitch, roll and heading.

    Parameters
    ----------
    pitch, roll, heading : float or array_like
        Pitch about x, roll about y, heading clockwise from north [rad].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``Rz(-heading) @ Rx(pitch) @ Ry(roll)`` [-].
    """
    return rot_z(-np.asarray(heading)) @ rot_x(pitch) @ rot_y(roll)


def euler_from_mat(mat_nb):
    """Pitch, roll and heading [rad] of ``mat_nb`` (..., 3, 3).

    Heading is returned in [0, 2 pi), pitch in [-pi/2, pi/2], roll in (-pi, pi].

    Parameters
    ----------
    mat_nb : array_like, shape (..., 3, 3)
        Attitude matrix ``C_b^n`` (n = ENU) [-].

    Returns
    -------
    pitch, roll, heading : ndarray, shape (...)
        Pitch about x, roll about y, heading clockwise from north [rad]; the
        inverse of :func:`mat_from_euler` away from pitch = +-pi/2.
    """
    m = np.asarray(mat_nb, dtype=float)
    pitch = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    roll = np.arctan2(-m[..., 2, 0], m[..., 2, 2])
    heading = np.mod(np.arctan2(m[..., 0, 1], m[..., 1, 1]), 2 * np.pi)
    return pitch, roll, heading


def quat_from_mat(mat):
    """Unit quaternion (..., 4), scalar first with non-negative scalar, of a DCM.

    Parameters
    ----------
    mat : array_like, shape (..., 3, 3)
        Direction cosine matrix ``mat_ab`` (orthonormal, determinant +1) [-].

    Returns
    -------
    ndarray, shape (..., 4)
        ``q_ab`` ``[w, x, y, z]`` with ``w >= 0`` (Shepperd's method) [-].
    """
    m = np.asarray(mat, dtype=float)
    tr = np.trace(m, axis1=-2, axis2=-1)
    cand = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    k = np.argmax(cand, -1)
    q = np.empty(m.shape[:-2] + (4,))
    # Shepperd's method: divide by the largest component for accuracy.
    w = np.sqrt(np.maximum(1.0 + 2.0 * np.take_along_axis(cand, k[..., None], -1)[..., 0] - tr, 0.0)) / 2.0
    d = 4.0 * w
    m01, m10 = m[..., 0, 1], m[..., 1, 0]
    m02, m20 = m[..., 0, 2], m[..., 2, 0]
    m12, m21 = m[..., 1, 2], m[..., 2, 1]
    opts = [
        np.stack([w, (m21 - m12) / d, (m02 - m20) / d, (m10 - m01) / d], -1),
        np.stack([(m21 - m12) / d, w, (m01 + m10) / d, (m02 + m20) / d], -1),
        np.stack([(m02 - m20) / d, (m01 + m10) / d, w, (m12 + m21) / d], -1),
        np.stack([(m10 - m01) / d, (m02 + m20) / d, (m12 + m21) / d, w], -1),
    ]
    for i in range(4):
        sel = k == i
        q[sel] = opts[i][sel]
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)
    return q


def mat_from_quat(q):
    """DCM (..., 3, 3) of a quaternion (..., 4), normalised first.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternion ``q_ab``, scalar first, any non-zero norm [-].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Direction cosine matrix ``mat_ab`` [-].
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_multiply(p, q):
    """Hamilton product ``p * q`` of quaternions (..., 4).

    Parameters
    ----------
    p, q : array_like, shape (..., 4)
        Quaternions, scalar first; batch dimensions broadcast [-].

    Returns
    -------
    ndarray, shape (..., 4)
        ``p * q``, scalar first (``q_ab * q_bc = q_ac``); not renormalised [-].
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, -1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], -1)


def quat_from_rotvec(rv):
    """Quaternion (..., 4) of a rotation vector (..., 3) [rad], exact for any size.

    Parameters
    ----------
    rv : array_like, shape (..., 3)
        Rotation vector: axis times angle [rad].

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternion ``[cos(a/2), sin(a/2) rv/a]``, scalar first (``a = |rv|``) [-].
    """
    rv = np.asarray(rv, dtype=float)
    a2 = np.sum(rv * rv, -1, keepdims=True)
    a = np.sqrt(a2)
    half = 0.5 * a
    # Series below 1e-4 rad keeps full precision where sin(a/2)/a is ill-conditioned.
    small = a < 1e-4
    k = np.where(small, 0.5 - a2 / 48.0, np.sin(half) / np.where(small, 1.0, a))
    return np.concatenate([np.cos(half), k * rv], -1)


def mat_from_rotvec(rv):
    """DCM (..., 3, 3) of a rotation vector (..., 3) [rad] (Rodrigues).

    Parameters
    ----------
    rv : array_like, shape (..., 3)
        Rotation vector: axis times angle [rad].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``exp([rv x])``; ``I + [rv x]`` to first order [-].
    """
    return mat_from_quat(quat_from_rotvec(rv))


def rotvec_from_mat(mat):
    """Rotation vector (..., 3) [rad] of a DCM, angle in [0, pi].

    Parameters
    ----------
    mat : array_like, shape (..., 3, 3)
        Direction cosine matrix [-].

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vector ``rv`` with ``mat = exp([rv x])`` and ``|rv|`` in [0, pi] [rad].
    """
    q = quat_from_mat(mat)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s < 1e-12, 2.0, ang / np.where(s < 1e-12, 1.0, s))
    return k * v


def small_angle_from_mat(mat_true, mat_computed):
    """Misalignment ``phi`` (..., 3) [rad] with ``mat_computed = exp(-[phi x]) mat_true``.

    For ``mat_nb`` pairs this is the attitude error in the navigation frame with the
    sign of the package convention (``mat_n'b = (I - [phi x]) mat_nb``).

    Parameters
    ----------
    mat_true, mat_computed : array_like, shape (..., 3, 3)
        True and computed direction cosine matrices (e.g. ``mat_nb`` and ``mat_n'b``) [-].

    Returns
    -------
    ndarray, shape (..., 3)
        ``phi`` [rad], the rotation vector of ``mat_true @ mat_computed.T``; exact for
        any size, equal to the small-angle misalignment to first order.
    """
    d = np.asarray(mat_true) @ np.swapaxes(np.asarray(mat_computed), -1, -2)
    return rotvec_from_mat(d)
