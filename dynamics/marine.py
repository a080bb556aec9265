"""Shared Fossen-form 6-DoF machinery for marine craft (AUV and ROV).

Equations of motion (Fossen 2021, eq. 10.1 with eq. 3.63, 6.43 and 4.6; NED world, FRD body)::

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau
    eta_dot = J_q(eta) nu,      nu_r = nu - nu_c,      nu_c = [R(q)^T v_c^n, 0, 0, 0]

where ``v_c^n`` is the ocean-current velocity in NED. Its body-frame derivative is kept consistent with the
vehicle's rotation and with a time-varying current (Fossen eq. 10.11)::

    d/dt v_c^b = R^T dv_c^n/dt - S(omega) v_c^b

so ``nu_dot = M^{-1} (tau - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g + M_A nu_c_dot)``
with ``M = M_RB + M_A``.

State vector (13): ``[x_n, y_n, z_n (m, NED), q_w, q_x, q_y, q_z, u, v, w (m/s, body), p, q, r (rad/s, body)]``.
Velocities are relative to the earth (not to the water).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sixdof.dynamics.backend import check_array, matvec, matvec_columns, namespace
from sixdof.dynamics.rotations import cross, quat_derivative, quat_normalize, quat_to_rotmat, skew

Array = Any

STATE_SIZE = 13
GRAVITY = 9.81  # m/s^2, Fossen's value for marine craft
RHO_SEAWATER = 1026.0  # kg/m^3

__all__ = [
    "effective_mass_terms",
    "check_inputs",
    "STATE_SIZE",
    "GRAVITY",
    "RHO_SEAWATER",
    "rigid_body_mass_matrix",
    "mass_matrices",
    "mass_matrix",
    "coriolis_from_mass",
    "coriolis_times",
    "matvec",
    "restoring_forces",
    "current_in_body",
    "marine_derivative",
    "normalize_state",
    "stage_controls",
    "kinetic_energy",
    "make_state",
    "fori",
    "rk4",
]


def rigid_body_mass_matrix(m: float, r_g: Array, I_g: Array) -> np.ndarray:
    """M_RB about the body origin CO (Fossen eq. 3.44) [kg, kg m, kg m^2].

    ``r_g`` is the CG position in body axes [m], ``I_g`` the 3x3 inertia about the CG [kg m^2].
    """
    xp = namespace(m, r_g, I_g)
    r_g = xp.asarray(r_g)
    S = skew(r_g)
    I_o = xp.asarray(I_g) - m * S @ S  # parallel axes theorem (Fossen eq. 3.37)
    top = xp.concatenate([m * xp.eye(3), -m * S], axis=1)
    bottom = xp.concatenate([m * S, I_o], axis=1)
    return xp.concatenate([top, bottom], axis=0)


def mass_matrices(m: Any, r_g: Array, I_g: Array, M_A: Array) -> tuple[Array, Array]:
    """(M_RB, M_A) about the CO [kg, kg m, kg m^2]: M_RB by Fossen eq. 3.44 (CG at ``r_g`` [m, body],
    inertia ``I_g`` (3x3) about the CG); ``M_A`` is a 6x6 added-mass matrix or its diagonal (6,)."""
    xp = namespace(r_g, I_g, M_A)
    M_A = xp.asarray(M_A)
    if M_A.ndim == 1:
        M_A = xp.diag(M_A)
    return rigid_body_mass_matrix(m, r_g, I_g), M_A


def mass_matrix(m: Any, r_g: Array, I_g: Array, M_A: Array) -> Array:
    """Total mass matrix M = M_RB + M_A (6x6) about the CO (the one definition for the AUV and the ROV)."""
    M_RB, M_A = mass_matrices(m, r_g, I_g, M_A)
    return M_RB + M_A


def effective_mass_terms(m: Any, r_g: Array, r_b: Array, I_g: Array, M_A: Array, effects: Any, xp: Any,
                         symmetrize: bool = False) -> tuple[Array, Array, Array, Array]:
    """(M_RB, M_A, r_g, r_b) of a craft with the ``cg_offset`` / ``cb_offset`` [m, FRD] and ``added_mass_scale``
    effects of ``effects`` applied (absent keys: nominal). ``symmetrize`` returns the symmetric part of M_RB."""
    r_g, r_b = xp.asarray(r_g), xp.asarray(r_b)
    if "cg_offset" in effects:
        r_g = r_g + xp.asarray(effects["cg_offset"])
    if "cb_offset" in effects:
        r_b = r_b + xp.asarray(effects["cb_offset"])
    M_A = xp.asarray(M_A)
    if "added_mass_scale" in effects:
        M_A = M_A * effects["added_mass_scale"]
    M_RB, M_A = mass_matrices(m, r_g, xp.asarray(I_g), M_A)
    if symmetrize:
        M_RB = 0.5 * (M_RB + M_RB.T)
    return M_RB, M_A, r_g, r_b


def check_inputs(x: Array, u: Array, v_c_n: Array | None, a_c_n: Array | None, control_size: int,
                 check: bool = True) -> tuple[Array, ...]:
    """Validated (x (13,), u (control_size,), v_c_n (3,), a_c_n (3,)); absent currents are zeros. ``check=False``
    (the envs, which detect divergence themselves) only fills the defaults."""
    if check:
        x = check_array("x", x, (STATE_SIZE,))
        u = check_array("u", u, (control_size,))
        if v_c_n is not None:
            v_c_n = check_array("v_c_n", v_c_n, (3,))
        if a_c_n is not None:
            a_c_n = check_array("a_c_n", a_c_n, (3,))
    xp = namespace(x)
    zero = xp.zeros(3, dtype=x.dtype)
    return x, u, zero if v_c_n is None else v_c_n, zero if a_c_n is None else a_c_n


def coriolis_from_mass(M: Array, nu: Array) -> Array:
    """C(nu) from a 6x6 mass matrix by Fossen's Theorem 3.2 (eq. 3.63).

    Applied to M_RB it gives C_RB, applied to M_A it gives C_A including the Munk moment. The result is
    skew-symmetric for symmetric M, so ``nu^T C(nu) nu = 0``.
    """
    xp = namespace(M, nu)
    M_sym = 0.5 * (M + M.T)
    a = M_sym[:3, :3] @ nu[:3] + M_sym[:3, 3:] @ nu[3:]
    b = M_sym[3:, :3] @ nu[:3] + M_sym[3:, 3:] @ nu[3:]
    Sa = skew(a)
    Sb = skew(b)
    Z = xp.zeros((3, 3), dtype=Sa.dtype)
    top = xp.concatenate([Z, -Sa], axis=1)
    bottom = xp.concatenate([-Sa, -Sb], axis=1)
    return xp.concatenate([top, bottom], axis=0)


def coriolis_times(M: Array, nu: Array) -> Array:
    """C(nu) nu of :func:`coriolis_from_mass` without forming C: with [a; b] = sym(M) nu (Fossen Theorem 3.2),
    ``C(nu) nu = [nu_2 x a; nu_1 x a + nu_2 x b]`` [N, N m]."""
    xp = namespace(M, nu)
    ab = matvec_columns(0.5 * (M + M.T), nu)
    a, b = ab[:3], ab[3:]
    v, w = nu[:3], nu[3:]
    return xp.concatenate([cross(w, a), cross(v, a) + cross(w, b)])


def restoring_forces(q: Array, W: Array, B: Array, r_g: Array, r_b: Array) -> Array:
    """g(eta) for weight W [N] at r_g and buoyancy B [N] at r_b (body, m); Fossen eq. 4.6 in quaternion form.

    In NED the weight acts along +z_n and buoyancy along -z_n; ``g = -[f; r_g x f_g + r_b x f_b]``.
    """
    xp = namespace(q, W, B, r_g, r_b)
    R = quat_to_rotmat(q)
    down_b = R[2, :]  # R^T e_z: the world down axis expressed in body coordinates
    f_g = W * down_b
    f_b = -B * down_b
    force = f_g + f_b
    moment = cross(xp.asarray(r_g), f_g) + cross(xp.asarray(r_b), f_b)
    return -xp.concatenate([force, moment])


def current_in_body(q: Array, omega: Array, v_c_n: Array, a_c_n: Array) -> tuple[Array, Array]:
    """Current velocity in body axes and its time derivative (Fossen eq. 10.11).

    Returns ``(nu_c, nu_c_dot)`` (6-vectors, angular parts zero; irrotational current).
    """
    xp = namespace(q, omega, v_c_n, a_c_n)
    R_T = quat_to_rotmat(q).T
    v_c_b = matvec(R_T, v_c_n)
    v_c_b_dot = matvec(R_T, a_c_n) - cross(omega, v_c_b)
    z = xp.zeros(3, dtype=v_c_b.dtype)
    return xp.concatenate([v_c_b, z]), xp.concatenate([v_c_b_dot, z])


def marine_derivative(
    x: Array,
    tau: Array,
    M_RB: Array,
    M_A: Array,
    damping: Array,
    g_eta: Array,
    nu_c: Array,
    nu_c_dot: Array,
    M_inv: Array,
) -> Array:
    """Assemble the state derivative of the 13-state marine model.

    ``damping`` is the vector D(nu_r) nu_r [N, N m] already evaluated by the vehicle model, ``g_eta`` the
    restoring vector, ``tau`` the control/environment force vector in body axes.
    """
    xp = namespace(x, tau, M_RB, M_A, damping, g_eta, nu_c)
    q = x[3:7]
    nu = x[7:13]
    nu_r = nu - nu_c
    if xp is np:  # BLAS matvecs: the rounding the trajectories in tests/data were pinned with
        C_RB = coriolis_from_mass(M_RB, nu)
        C_A = coriolis_from_mass(M_A, nu_r)
        rhs = tau - C_RB @ nu - C_A @ nu_r - damping - g_eta + M_A @ nu_c_dot
        nu_dot = M_inv @ rhs
    else:  # written out: under vmap every term is elementwise over the batch (no batched 6x6 matrices)
        rhs = (tau - coriolis_times(M_RB, nu) - coriolis_times(M_A, nu_r) - damping - g_eta
               + matvec_columns(M_A, nu_c_dot))
        nu_dot = matvec_columns(M_inv, rhs)
    p_dot = matvec(quat_to_rotmat(q), nu[:3])
    q_dot = quat_derivative(q, nu[3:])
    return xp.concatenate([p_dot, q_dot, nu_dot])


def stage_controls(u_mid: Array | None, u_end: Array | None, u: Array, substeps: int, size: int,
                   check: bool = True) -> tuple[Array, Array] | None:
    """``(u_mid, u_end)`` for a step whose controls vary over it (both given, one substep), ``None`` for held
    controls; ``check`` validates their shapes ``(size,)``."""
    if u_mid is None and u_end is None:
        return None
    if u_mid is None or u_end is None or substeps != 1:
        raise ValueError(f"controls that vary over the step need both u_mid and u_end and substeps=1, got "
                         f"u_mid={'set' if u_mid is not None else None}, u_end={'set' if u_end is not None else None}, "
                         f"substeps={substeps}")
    if check:
        u_mid = check_array("u_mid", u_mid, (size,))
        u_end = check_array("u_end", u_end, (size,))
    return u_mid, u_end


def normalize_state(x: Array) -> Array:
    """Renormalise the quaternion of a 13-state (applied after each integration step)."""
    xp = namespace(x)
    return xp.concatenate([x[:3], quat_normalize(x[3:7]), x[7:]])


def kinetic_energy(x: Array, M: Array, nu_c: Array | None = None) -> Array:
    """0.5 nu_r^T M nu_r [J] (nu_r = nu when no current is given)."""
    nu = x[7:13]
    if nu_c is not None:
        nu = nu - nu_c
    return 0.5 * nu @ (0.5 * (M + M.T)) @ nu


def make_state(
    position_ned: Any = (0.0, 0.0, 0.0),
    euler: Any = (0.0, 0.0, 0.0),
    nu: Any = (0.0,) * 6,
) -> np.ndarray:
    """Build a 13-state from NED position [m], zyx Euler angles [rad] and body velocities."""
    from sixdof.dynamics.rotations import euler_to_quat

    q = euler_to_quat(*np.asarray(euler, dtype=np.float64))
    return np.concatenate([np.asarray(position_ned, float), q, np.asarray(nu, float)])


def fori(n: int, body: Any, carry: Any, xp: Any) -> Any:
    """``for j in range(n): carry = body(j, carry)``; a ``lax.fori_loop`` under JAX (one traced body, so a
    jitted step compiles the body once instead of ``n`` unrolled copies), except for ``n == 1``: one call, no
    loop (under ``vmap`` a loop moves every carried value's batch axis to the front and keeps XLA from fusing
    across it)."""
    if n == 1:
        return body(0, carry)
    if xp is not np:
        import jax

        return jax.lax.fori_loop(0, n, body, carry)
    for j in range(n):
        carry = body(j, carry)
    return carry


_RK4_C = (0.0, 0.5, 0.5, 1.0)  # classical RK4 nodes
_RK4_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)  # and weights


def rk4(f: Any, x: Array, h: Any, args: tuple, xp: Any, finite_guard: bool = False,
        args_mid: tuple | None = None, args_end: tuple | None = None, unroll_stages: bool = True) -> Array:
    """One classical RK4 step ``x + h sum_i b_i k_i`` of ``x_dot = f(x, *args)`` (args held), its four stages
    traced as copies (default ``unroll_stages``: no XLA loop between them, at a longer compile), or with
    ``unroll_stages=False`` as a loop over them (:func:`fori`: JAX traces the derivative once).

    The copies: the vector ROV env ran 1.06x-1.22x the steps/s of the loop at N = 4096 over five in-process A/B
    runs (median 1.10x; N = 1024 1.27x, N = 64 0.87x / 1.10x, single env 1.02x) for 1.2 s more compile
    (gym.make + first step, cache off: 4.3 -> 5.5 s); AUVDepth-v0 1.07x / 1.17x and AUVWaypoint-v0 1.07x / 1.08x
    at N = 4096 / 1024 (15 rounds, with :func:`fori`'s one-trip loop dropped as well).

    ``args_mid`` / ``args_end``: the arguments at t + h/2 (stages 2, 3) and t + h (stage 4) for inputs that vary
    over the step, as in :func:`sixdof.dynamics.integrators.rk4_step` (4th order for a smooth input); under JAX
    only the arguments that differ from ``args`` are selected per stage.
    ``finite_guard``: non-finite stage inputs and results are replaced by 1e3, so that a blown-up state never
    raises inside numpy (the caller detects divergence itself)."""
    c = xp.asarray(_RK4_C, dtype=x.dtype) if xp is not np else _RK4_C
    b = xp.asarray(_RK4_B, dtype=x.dtype) if xp is not np else _RK4_B
    mid = args if args_mid is None else args_mid
    end = args if args_end is None else args_end

    def stage_args(i: Any) -> tuple:
        if mid is args and end is args:
            return args
        if isinstance(i, int):  # numpy, or the stages traced as copies: pick the arguments, no select
            return args if i == 0 else (end if i == 3 else mid)
        return tuple(a0 if (am is a0 and ae is a0) else xp.where(i == 0, a0, xp.where(i == 3, ae, am))
                     for a0, am, ae in zip(args, mid, end))

    def stage(i, carry):
        k, acc = carry
        xs = x + (c[i] * h) * k
        if finite_guard:
            xs = xp.where(xp.isfinite(xs), xs, 1e3)
        k = f(xs, *stage_args(i))
        return k, acc + b[i] * k

    zero = xp.zeros_like(x)
    if unroll_stages:
        carry = (zero, zero)
        for i in range(4):
            carry = stage(i, carry)
        acc = carry[1]
    else:
        _, acc = fori(4, stage, (zero, zero), xp)
    x = x + h * acc
    return xp.where(xp.isfinite(x), x, 1e3) if finite_guard else x
