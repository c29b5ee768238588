"""schedopt: optimal rotation schedules for the initial alignment of rotary SINS.

Conventions (written once, followed everywhere)
-----------------------------------------------
Frames
    ``n``  navigation frame, local geographic East-North-Up (ENU).
    ``b``  body (carrier) frame: x right, y forward, z up.
    ``s``  IMU frame. It turns relative to ``b`` on a gimbal mechanism; at the
    reference (all gimbal angles zero) ``s`` coincides with ``b``.
    ``e``/``i`` Earth-fixed and inertial frames.
Direction cosine matrices
    ``mat_ab`` (written ``C_b^a`` in the literature) maps vectors resolved in
    frame ``b`` into frame ``a``: ``v_a = mat_ab @ v_b``. ``mat_nb`` is the
    attitude, ``mat_bs`` the IMU orientation in the body.
Rotation sense
    Counter-clockwise (right-handed) positive. ``Rz(alpha)`` is the matrix
    ``[[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]]``; an IMU index angle ``alpha``
    about z gives ``mat_bs = Rz(alpha)``.
Gimbal model
    Up to three gimbals, outer to inner z, x, y:
    ``mat_bs = Rz(a_z) @ Rx(a_x) @ Ry(a_y)``. A single-axis system uses z only.
    Each position of a schedule sets one gimbal angle; the others keep theirs.
Euler angles
    Pitch ``theta`` (about x), roll ``gamma`` (about y), heading ``psi``
    measured clockwise from north: ``mat_nb = Rz(-psi) @ Rx(theta) @ Ry(gamma)``.
Small misalignment
    ``phi`` is the rotation from the true ``n`` to the computed ``n'``:
    ``mat_n'b = (I - [phi x]) mat_nb`` (paper eq. 24 corrects with ``I + [phi x]``).
    At a level attitude the heading error is ``dpsi = +phi_U``; in general the
    Euler errors follow from phi through :func:`schedopt.errormodel.euler_error_jacobian`.
Error states (order)
    ``[dV_E, dV_N, dV_U, phi_E, phi_N, phi_U, eps_x, eps_y, eps_z,
    nabla_x, nabla_y, nabla_z]``; drifts ``eps`` and biases ``nabla`` resolved
    in the IMU frame ``s``. Extended models append gyro then accelerometer
    scale-factor errors ``[kg_x, kg_y, kg_z, ka_x, ka_y, ka_z]``; the
    ``misalignment`` model then appends the gyro and accelerometer misalignments
    ``[mg_xy, mg_xz, mg_yx, mg_yz, mg_zx, mg_zy, ma_xy, ..., ma_zy]`` [rad].
Units
    SI and radians everywhere inside the code. Engineering units (deg, deg/h,
    ug, ...) appear only in problem files, the CLI, reports and JSON output;
    the conversion constants live in :mod:`schedopt.units`.
Noise
    White noises are given by their root power spectral density: angle random
    walk ``[rad/sqrt(s)]``, velocity random walk ``[m/s/sqrt(s)]``.
"""

__version__ = "0.1.0"
