"""Attitude kinematics: unit quaternions (scalar first), rotation matrices, Euler angles, Fossen's J.

Conventions (used by every vehicle in sixdof):

* Quaternion ``q = [q_w, q_x, q_y, q_z]`` (Hamilton product, scalar first) is the attitude of the body
  frame relative to the world frame: ``v_world = R(q) @ v_body``.
* Euler angles ``(phi, theta, psi)`` = (roll, pitch, yaw) in rad, zyx convention (Fossen 2021, eq. 2.18):
  ``R = Rz(psi) Ry(theta) Rx(phi)``. They are used only for input/output and display.
* Marine vehicles: world NED, body FRD. Quadcopters: world ENU, body FLU (the Crazyflie's frames).
  The formulas here are frame-agnostic.

All functions accept numpy or JAX arrays and return arrays of the same namespace.
References: T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021,
Sec. 2.2 (Euler angles) and 2.3 (unit quaternions).
"""

from __future__ import annotations

import numpy as np

from sixdof.dynamics.backend import Array, namespace, stack

__all__ = [
    "cross",
    "cross_components",
    "skew",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_to_rotmat",
    "quat_rate_matrix",
    "quat_derivative",
    "quat_derivative_components",
    "euler_to_quat",
    "quat_to_euler",
    "euler_to_rotmat",
    "rotate",
    "rotate_inverse",
    "J_quat",
]


def cross(a: Array, b: Array) -> Array:
    """a x b for 3-vectors, written out by components (on numpy about 10x cheaper than np.cross, which spends
    ~80 us on axis handling for a 3-vector; the same products and differences)."""
    if type(a) is np.ndarray and type(b) is np.ndarray and a.dtype == _F64 and b.dtype == _F64 \
            and a.shape == _VEC3 and b.shape == _VEC3:
        # float64 3-vectors on numpy: Python float math (the same IEEE products and differences, bit-identical)
        # costs ~1 us where indexing and ufuncs on the 3-vectors cost ~5 us
        a0, a1, a2 = a.tolist()
        b0, b1, b2 = b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    return stack(namespace(a, b), list(cross_components(a, b)))


def cross_components(a: Array, b: Array) -> tuple:
    """a x b on components: ``a``, ``b`` sequences of 3 scalars (or of batched arrays); returns the 3 components."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


_F64, _VEC3 = np.dtype(np.float64), (3,)


def skew(v: Array) -> Array:
    """Skew-symmetric cross-product matrix S(v) with S(v) w = v x w (Fossen eq. 2.8)."""
    xp = namespace(v)
    z = xp.zeros_like(v[0])
    return stack(xp,
        [
            stack(xp, [z, -v[2], v[1]]),
            stack(xp, [v[2], z, -v[0]]),
            stack(xp, [-v[1], v[0], z]),
        ]
    )


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product a ⊗ b for scalar-first quaternions."""
    xp = namespace(a, b)
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return stack(xp,
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: Array) -> Array:
    xp = namespace(q)
    return stack(xp, [q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: Array) -> Array:
    """Project onto the unit sphere (applied after every integration step)."""
    xp = namespace(q)
    return q / xp.sqrt(xp.sum(q * q))


def quat_to_rotmat(q: Array) -> Array:
    """Rotation matrix R(q) (body -> world) of a unit quaternion (Fossen eq. 2.72)."""
    xp = namespace(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return stack(xp,
        [
            stack(xp, [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)]),
            stack(xp, [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)]),
            stack(xp, [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]),
        ]
    )


def quat_rate_matrix(q: Array) -> Array:
    """T(q) (4x3) with q_dot = T(q) omega_body (Fossen eq. 2.78)."""
    xp = namespace(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return 0.5 * stack(xp,
        [
            stack(xp, [-x, -y, -z]),
            stack(xp, [w, -z, y]),
            stack(xp, [z, w, -x]),
            stack(xp, [-y, x, w]),
        ]
    )


def quat_derivative_components(q: Array, omega_body: Array) -> tuple:
    """q_dot = 1/2 q ⊗ [0, omega] = T(q) omega (Fossen eq. 2.78) on components: ``q`` = (w, x, y, z) and
    ``omega_body`` = (p, q, r) [rad/s] as sequences of scalars (or of batched arrays); returns the 4 components."""
    w, a, b, c = q
    p, r, s = omega_body
    return (0.5 * (-a * p - b * r - c * s), 0.5 * (w * p - c * r + b * s), 0.5 * (c * p + w * r - a * s),
            0.5 * (-b * p + a * r + w * s))


def quat_derivative(q: Array, omega_body: Array) -> Array:
    """q_dot = 0.5 q ⊗ [0, omega] = T(q) omega for body angular velocity omega [rad/s].

    numpy: ``T(q) @ omega`` (the BLAS rounding the pinned trajectories were written with). JAX: the four sums
    written out (:func:`quat_derivative_components`), so that under vmap they are elementwise over the batch
    instead of a batched (4, 3) dot and the transposed copy of T it needs (AUVDepth-v0 vector step at
    N = 4096: 1.08x, in-process A/B)."""
    xp = namespace(q, omega_body)
    if xp is np:
        return quat_rate_matrix(q) @ omega_body
    return stack(xp, list(quat_derivative_components((q[0], q[1], q[2], q[3]),
                                                     (omega_body[0], omega_body[1], omega_body[2]))))


def euler_to_quat(phi: Array, theta: Array, psi: Array) -> Array:
    """Unit quaternion from zyx Euler angles [rad] (Fossen eq. 2.87 inverse)."""
    xp = namespace(phi, theta, psi)
    cr, sr = xp.cos(phi / 2), xp.sin(phi / 2)
    cp, sp = xp.cos(theta / 2), xp.sin(theta / 2)
    cy, sy = xp.cos(psi / 2), xp.sin(psi / 2)
    return stack(xp,
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_euler(q: Array) -> Array:
    """zyx Euler angles [phi, theta, psi] in rad from a unit quaternion."""
    xp = namespace(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    phi = xp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = xp.arcsin(xp.clip(2 * (w * y - x * z), -1.0, 1.0))
    psi = xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return stack(xp, [phi, theta, psi])


def euler_to_rotmat(phi: Array, theta: Array, psi: Array) -> Array:
    """R = Rz(psi) Ry(theta) Rx(phi) (Fossen eq. 2.18)."""
    return quat_to_rotmat(euler_to_quat(phi, theta, psi))


def rotate(q: Array, v_body: Array) -> Array:
    """Body -> world: R(q) v."""
    return quat_to_rotmat(q) @ v_body


def rotate_inverse(q: Array, v_world: Array) -> Array:
    """World -> body: R(q)^T v."""
    return quat_to_rotmat(q).T @ v_world


def J_quat(q: Array) -> Array:
    """Fossen's 7x6 kinematic transformation J_q(eta) = blockdiag(R(q), T(q)) (eq. 2.83).

    eta_dot = J_q(eta) nu with eta = [p_n (3), q (4)], nu = [v_b (3), omega_b (3)].
    """
    xp = namespace(q)
    R = quat_to_rotmat(q)
    T = quat_rate_matrix(q)
    top = xp.concatenate([R, xp.zeros((3, 3), dtype=R.dtype)], axis=1)
    bottom = xp.concatenate([xp.zeros((4, 3), dtype=T.dtype), T], axis=1)
    return xp.concatenate([top, bottom], axis=0)
