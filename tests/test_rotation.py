import numpy as np
from numpy.testing import assert_allclose

from schedopt import rotation as r


def _rng():
    return np.random.default_rng(11)


def test_elementary_rotations_are_ccw():
    # Rz(90 deg) takes x to y; Rx(90 deg) takes y to z; Ry(90 deg) takes z to x.
    assert_allclose(r.rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    assert_allclose(r.rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    assert_allclose(r.rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)


def test_heading_is_clockwise_from_north():
    # Heading 90 deg: the forward axis (b y) points east; heading 0: north.
    assert_allclose(r.mat_from_euler(0, 0, np.pi / 2) @ [0, 1, 0], [1, 0, 0], atol=1e-15)
    assert_allclose(r.mat_from_euler(0, 0, 0.0) @ [0, 1, 0], [0, 1, 0], atol=1e-15)
    # Positive pitch raises the nose (forward axis gets an up component).
    assert r.mat_from_euler(0.1, 0, 0)[2, 1] > 0


def test_euler_round_trip_and_orthonormality():
    rng = _rng()
    p = rng.uniform(-1.5, 1.5, 200)
    ro = rng.uniform(-3.1, 3.1, 200)
    h = rng.uniform(0, 2 * np.pi, 200)
    m = r.mat_from_euler(p, ro, h)
    assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-14)
    assert_allclose(np.linalg.det(m), 1.0, atol=1e-14)
    p2, ro2, h2 = r.euler_from_mat(m)
    assert_allclose(p2, p, atol=1e-12)
    assert_allclose(ro2, ro, atol=1e-12)
    assert_allclose(h2, h, atol=1e-12)


def test_quaternion_round_trip_and_product():
    rng = _rng()
    rv = rng.normal(size=(100, 3))
    m = r.mat_from_rotvec(rv)
    q = r.quat_from_mat(m)
    assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    assert_allclose(r.mat_from_quat(q), m, atol=1e-14)
    # The Hamilton product composes rotations like DCM products.
    q1, q2 = q[:50], q[50:]
    assert_allclose(r.mat_from_quat(r.quat_multiply(q1, q2)), m[:50] @ m[50:], atol=1e-14)


def test_rotvec_round_trip_small_and_large():
    rng = _rng()
    for scale in (1e-9, 1e-5, 1e-2, 1.0, 3.0):
        rv = rng.normal(size=(50, 3))
        rv *= scale / np.linalg.norm(rv, axis=1, keepdims=True)
        assert_allclose(r.rotvec_from_mat(r.mat_from_rotvec(rv)), rv, atol=1e-15 + 1e-13 * scale)


def test_rodrigues_matches_series_expm():
    from scipy.linalg import expm
    rv = np.array([0.3, -1.2, 0.7])
    assert_allclose(r.mat_from_rotvec(rv), expm(r.skew(rv)), atol=1e-14)


def test_small_angle_convention():
    # mat_computed = (I - [phi x]) mat_true to first order gives back phi.
    phi = np.array([2e-5, -3e-5, 4e-5])
    m = r.mat_from_euler(0.1, 0.2, 1.0)
    mc = r.mat_from_rotvec(-phi) @ m
    assert_allclose(r.small_angle_from_mat(m, mc), phi, rtol=1e-9)
    # Level attitude: the heading error equals +phi_U.
    _, _, h0 = r.euler_from_mat(r.mat_from_euler(0, 0, 1.0))
    _, _, h1 = r.euler_from_mat(r.mat_from_rotvec([0, 0, -1e-4]) @ r.mat_from_euler(0, 0, 1.0))
    assert_allclose(h1 - h0, 1e-4, rtol=1e-9)
