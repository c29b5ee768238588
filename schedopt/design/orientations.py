"""Distinct physical orientations of a schedule.

Two positions hold the IMU in the same physical orientation when their ``C_s^b``
agree, whatever the gimbal angles say: 0 and 360 deg about z are one orientation,
and so are 180 and 180.2 deg for the purposes of a schedule. Positions are grouped
when the rotation between their ``C_s^b`` is smaller than
:data:`ORIENTATION_TOLERANCE` (linked transitively), so that a design can say when
fewer than N distinct orientations are optimal.
"""

import numpy as np

from .. import units
from .._xp import mat_bs

#: Largest rotation angle between two ``C_s^b`` of one orientation [rad] (3 deg).
ORIENTATION_TOLERANCE = 3.0 * units.DEG


def rotation_angle(mat_a, mat_b):
    """Angle of the rotation ``A^T B`` [rad], accurate for small and large angles.

    Parameters
    ----------
    mat_a, mat_b : array_like (3, 3)
        Rotation matrices (e.g. two ``C_s^b``) [-].

    Returns
    -------
    float
        Rotation angle in ``[0, pi]`` [rad].
    """
    r = np.asarray(mat_a).T @ np.asarray(mat_b)
    s = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    c = 0.5 * (np.trace(r) - 1.0)
    return float(np.arctan2(s, c))


def distinct_orientations(schedule, tolerance=ORIENTATION_TOLERANCE):
    """The positions of a schedule grouped by physical orientation.

    Parameters
    ----------
    schedule : Schedule
        The schedule (its gimbal angles [rad] per position).
    tolerance : float
        Largest rotation between the ``C_s^b`` of positions of one group [rad].

    Returns
    -------
    list of dict
        In order of first visit: ``positions`` (1-based), ``gimbal_deg`` (z, x, y
        gimbal angles of the first of them) [deg], ``angles_deg`` (index angle of
        every position of the group) [deg], ``dwell_s`` (total dwell) [s] and
        ``spread_deg`` (largest rotation between two of its orientations) [deg].
    """
    g = schedule.gimbal_angles
    mats = mat_bs(g.T)
    n = len(mats)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if rotation_angle(mats[i], mats[j]) < tolerance:
                parent[root(j)] = root(i)
    groups = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    out = []
    for members in sorted(groups.values(), key=lambda m: m[0]):
        spread = max((rotation_angle(mats[a], mats[b]) for a in members for b in members), default=0.0)
        out.append({"positions": [i + 1 for i in members],
                    "gimbal_deg": [float(v) for v in g[members[0]] / units.DEG],
                    "angles_deg": [float(schedule.positions[i].angle / units.DEG) for i in members],
                    "dwell_s": float(sum(schedule.positions[i].dwell for i in members)),
                    "spread_deg": float(spread / units.DEG)})
    return out


def describe(groups, n_positions):
    """One sentence on the distinct orientations, or ``""`` when all positions differ.

    Parameters
    ----------
    groups : list of dict
        Groups of :func:`distinct_orientations` (their ``positions`` are used).
    n_positions : int
        Number of positions N of the schedule.

    Returns
    -------
    str
        The sentence naming the positions that coincide, or ``""``.
    """
    if len(groups) >= n_positions:
        return ""
    same = "; ".join(" and ".join(str(p) for p in gr["positions"]) for gr in groups if len(gr["positions"]) > 1)
    return (f"the {n_positions} positions visit only {len(groups)} distinct orientation"
            f"{'s' if len(groups) != 1 else ''} (positions {same} coincide within "
            f"{ORIENTATION_TOLERANCE / units.DEG:g} deg): the optimum returns to an orientation it has held "
            f"rather than using {n_positions} different ones")
