"""BlueROV2 Heavy: 6-DoF Fossen model of an 8-thruster open-frame ROV (NED world, FRD body).

Equations of motion (Fossen 2021, eq. 10.1 with eq. 3.63, 6.43 and 4.6), shared with the AUV through
:mod:`sixdof.dynamics.marine`::

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = B_T f
    D(nu_r) nu_r = (D_lin + D_quad |nu_r|) * nu_r          (diagonal, elementwise)
    nu_r = nu - [R(q)^T v_c^n, 0, 0, 0]

``f`` (8) are the thruster forces [N], saturated per thruster to ``[thrust_min, thrust_max]`` before they
enter the wrench; ``B_T`` (6x8) is the thrust allocation matrix, column i = [d_i; r_i x d_i] with the thruster
position ``r_i`` [m] and unit thrust direction ``d_i`` in body FRD (:func:`allocation_matrix`).

State (13): ``[x_n, y_n, z_n (m, NED), q_w, q_x, q_y, q_z, u, v, w (m/s, body, earth-relative), p, q, r
(rad/s, body)]`` (:data:`sixdof.dynamics.marine.STATE_SIZE`); control (8): thruster forces [N].

Identifiable effects: ``ROVParams.effects`` (name -> array, :data:`~sixdof.dynamics.marine_effects.ROV_EFFECTS`,
absent = neutral and free). The physical ones act here: constants (buoyancy_offset, cg/cb_offset,
added_mass_scale, damping_*_scale) in :func:`rov_constants`, the thrusters (saturation, then dead_band and
thrust_factor) in :func:`thruster_forces`, current_ned added to the caller's current. :func:`rov_step`
computes the constants once per call (or takes ``consts``) and reuses them in every RK4 stage and substep.

Parameters: von Benzon, Sorensen, Uth, Jouffroy, Liniger, Pedersen, "An Open-Source Benchmark Simulator:
Control of a BlueROV2 Underwater Robot", J. Mar. Sci. Eng. 2022, 10(12), 1898, Table A1 (BlueROV2 Heavy):
mass 13.5 kg, displaced volume 0.0134 m^3, inertia diag(0.26, 0.23, 0.37) kg m^2, CG at the origin, CB
1 cm above it, added mass, linear and quadratic damping, thruster positions. The paper's thruster-direction
signs are replaced by ArduSub's (positive force = the T200's stronger "forward" direction, see
:data:`THRUSTER_DIRECTIONS`) so that the asymmetric T200 limits apply to the correct sign. Thrust limits:
Blue Robotics T200 technical details at 16 V, 5.25 kgf (51.5 N) forward / 4.1 kgf (40.2 N) reverse.

Default buoyancy: the paper's volume in sea water (rho = 1026 kg/m^3, g = 9.81 m/s^2) gives
B = 134.87 N > W = 132.44 N, i.e. 2.44 N (0.25 kgf) positive, as Blue Robotics recommends trimming the
vehicle. (In fresh water, rho = 1000, the same volume makes it 0.98 N heavy: ``bluerov2_heavy(1000.0)``.)

Default time step ``DEFAULT_DT = 0.02 s`` (RK4). The velocity dynamics are damping dominated; their
linearisation about a steady motion nu has the rates lambda_i = (D_lin,i + 2 D_quad,i |nu_i|) / M_ii.
At rest the fastest is pitch, 0.8 / 0.365 = 2.2 1/s. The fastest modes appear at full actuation, where
the quadratic terms dominate. Steady motions under a saturated single-axis wrench from :func:`allocate`
(default parameters) and the largest eigenvalue of the 6x6 velocity Jacobian there (real, damping):
roll 5.4 rad/s -> 29 1/s, yaw 4.5 rad/s -> 23 1/s, pitch 5.6 rad/s -> 17 1/s, sway 0.72 m/s -> 15 1/s,
surge 0.85 m/s -> 13 1/s, heave 0.96 m/s down / 0.84 m/s up -> 12 / 11 1/s. The slow modes include the
physical instabilities of the model (Table A1 has no linear sway/yaw damping): straight surge is
Munk-unstable in sway-yaw, lambda = u sqrt((m + A11)(A22 - A11) / (M22 M66)) = 1.11 u [1/s]. The restoring
(metacentric) roll/pitch oscillations are slow, sqrt(B |z_b| / (I + M_A)) = 1.7 / 1.9 rad/s. So
lambda dt <= 0.58 at dt = 0.02 s: well inside RK4's real-axis stability limit 2.785 (dt < 0.1 s) and
accurate (local error ~ (lambda dt)^5 / 120 < 1e-3; checked in tests/test_rov.py). Larger steps up to
~0.05 s stay stable but lose accuracy at full actuation; use ``substeps`` for control periods > 0.02 s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from sixdof.dynamics import marine
from sixdof.dynamics.backend import check_array, matvec, namespace
from sixdof.dynamics.effects import make_effects
from sixdof.dynamics.marine_effects import (
    ROV_EFFECTS,
    apply_actuator_effects,
    check_marine_effects,
    effects_of,
    with_current_offset,
)
from sixdof.dynamics.params import array_field, params_dataclass, require_positive, require_spd
from sixdof.dynamics.rotations import cross, quat_derivative_components
from sixdof.dynamics.rotations import cross_components as _cross

Array = Any
Vec = Any  # a sequence of scalars (the components of a small vector)

__all__ = [
    "STATE_SIZE",
    "CONTROL_SIZE",
    "N_THRUSTERS",
    "DEFAULT_DT",
    "DISPLACED_VOLUME",
    "THRUSTER_POSITIONS",
    "THRUSTER_DIRECTIONS",
    "ROVParams",
    "ROVConstants",
    "ROV_EFFECTS",
    "bluerov2_heavy",
    "rov_constants",
    "mass_matrix",
    "allocation_matrix",
    "allocate",
    "wrench_allocation",
    "saturate",
    "thruster_forces",
    "command_to_thrust",
    "rov_forces",
    "rov_derivative",
    "rov_step",
]

STATE_SIZE = marine.STATE_SIZE
CONTROL_SIZE = 8
N_THRUSTERS = 8
DEFAULT_DT = 0.02  # s, see the module docstring

# --- von Benzon et al. 2022, Table A1 (BlueROV2 Heavy) ---------------------------------------------------
MASS = 13.5  # kg, in air, incl. battery and ballast
DISPLACED_VOLUME = 0.0134  # m^3
INERTIA_DIAG = (0.26, 0.23, 0.37)  # kg m^2, I_x, I_y, I_z about the CG (CAD)
R_G = (0.0, 0.0, 0.0)  # m, CG = body origin CO
R_B = (0.0, 0.0, -0.01)  # m, CB 1 cm above the CG (FRD: z down)
# Added mass -X_udot, -Y_vdot, -Z_wdot [kg], -K_pdot, -M_qdot, -N_rdot [kg m^2] (Table A1; the table lists the
# magnitudes, the Fossen sign convention makes the derivatives negative).
ADDED_MASS = (6.36, 7.12, 18.68, 0.189, 0.135, 0.222)
# Linear damping -X_u, -Y_v, -Z_w [N s/m], -K_p, -M_q, -N_r [N m s/rad] (Table A1).
DAMPING_LINEAR = (13.7, 0.0, 33.0, 0.0, 0.8, 0.0)
# Quadratic damping -X_u|u|, -Y_v|v|, -Z_w|w| [N s^2/m^2], -K_p|p|, -M_q|q|, -N_r|r| [N m s^2/rad^2] (Table A1).
DAMPING_QUADRATIC = (141.0, 217.0, 190.0, 1.19, 0.47, 1.5)

# Thruster positions in body FRD [m] (Table A1: r_1234 = (0.156, 0.111, 0.085) horizontal, 8.5 cm below the CO,
# r_5678 = (0.120, 0.218, 0) vertical, mirrored to the four corners). Numbering as in the paper and in
# ArduSub's "vectored6dof" frame: 1 front-right, 2 front-left, 3 rear-right, 4 rear-left (horizontal, vectored
# at 45 deg), 5 front-right, 6 front-left, 7 rear-right, 8 rear-left (vertical).
THRUSTER_POSITIONS = (
    (0.156, 0.111, 0.085),
    (0.156, -0.111, 0.085),
    (-0.156, 0.111, 0.085),
    (-0.156, -0.111, 0.085),
    (0.120, 0.218, 0.0),
    (0.120, -0.218, 0.0),
    (-0.120, 0.218, 0.0),
    (-0.120, -0.218, 0.0),
)
_S = float(np.sqrt(0.5))
# Unit direction of a positive thruster force (the T200's forward, stronger direction: water drawn in at the
# cable/nose side). From ArduSub AP_Motors6DOF.cpp, SUB_FRAME_VECTORED_6DOF forward/lateral/throttle factors:
# the vectored thrusters point outwards (front pair backwards, rear pair forwards), the vertical thrusters push
# down (throttle factor -1). The paper's Table A1 uses the opposite sign for all eight.
THRUSTER_DIRECTIONS = (
    (-_S, _S, 0.0),
    (-_S, -_S, 0.0),
    (_S, _S, 0.0),
    (_S, -_S, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, 0.0, 1.0),
    (0.0, 0.0, 1.0),
    (0.0, 0.0, 1.0),
)
# Blue Robotics T200 technical details, 16 V: max forward 5.25 kgf = 51.5 N, max reverse 4.1 kgf = 40.2 N.
T200_MAX_FORWARD_16V = 51.5  # N
T200_MAX_REVERSE_16V = -40.2  # N


@params_dataclass
class ROVParams:
    """BlueROV2 Heavy parameters (default: von Benzon et al. 2022 Table A1 in sea water, T200 at 16 V).

    Body axes FRD, origin CO at the CG. Diagonal vectors are ordered (surge, sway, heave, roll, pitch, yaw).
    """

    mass: float = MASS  # kg
    inertia: Any = array_field(np.diag(INERTIA_DIAG))  # 3x3 kg m^2, about the CG
    r_g: Any = array_field(R_G)  # m, CG in body axes
    r_b: Any = array_field(R_B)  # m, CB in body axes
    W: float = MASS * marine.GRAVITY  # N, weight m g = 132.44 N
    B: float = marine.RHO_SEAWATER * marine.GRAVITY * DISPLACED_VOLUME  # N, buoyancy rho g V = 134.87 N
    added_mass: Any = array_field(ADDED_MASS)  # diag(M_A): kg (surge..heave), kg m^2 (roll..yaw)
    damping_linear: Any = array_field(DAMPING_LINEAR)  # N s/m, N m s/rad (positive = dissipative)
    damping_quadratic: Any = array_field(DAMPING_QUADRATIC)  # N s^2/m^2, N m s^2/rad^2
    thruster_positions: Any = array_field(THRUSTER_POSITIONS)  # 8x3 m, body FRD
    thruster_directions: Any = array_field(THRUSTER_DIRECTIONS)  # 8x3 unit vectors, body FRD
    thrust_max: Any = array_field((T200_MAX_FORWARD_16V,) * N_THRUSTERS)  # 8, N (>= 0)
    thrust_min: Any = array_field((T200_MAX_REVERSE_16V,) * N_THRUSTERS)  # 8, N (<= 0)
    # identifiable effects, name -> array (absent = neutral): see sixdof.dynamics.marine_effects.ROV_EFFECTS
    effects: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.effects, Mapping):
            object.__setattr__(self, "effects", make_effects(ROV_EFFECTS, self.effects))

    def validate(self) -> None:
        if isinstance(self.effects, Mapping):
            check_marine_effects(ROV_EFFECTS, self.effects)
        require_positive("mass", self.mass, "kg")
        require_positive("W", self.W, "N")
        require_positive("B", self.B, "N")
        _require_shape("inertia", self.inertia, (3, 3))
        inertia = np.asarray(self.inertia, dtype=np.float64)
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(inertia).max())):
            raise ValueError(f"parameter inertia must be symmetric, got {inertia.tolist()}")
        require_spd("inertia", inertia)
        for name, shape in (
            ("r_g", (3,)),
            ("r_b", (3,)),
            ("added_mass", (6,)),
            ("damping_linear", (6,)),
            ("damping_quadratic", (6,)),
            ("thruster_positions", (N_THRUSTERS, 3)),
            ("thruster_directions", (N_THRUSTERS, 3)),
            ("thrust_max", (N_THRUSTERS,)),
            ("thrust_min", (N_THRUSTERS,)),
        ):
            _require_shape(name, getattr(self, name), shape)
        for name in ("damping_linear", "damping_quadratic"):
            d = np.asarray(getattr(self, name), dtype=np.float64)
            if np.any(d < 0):
                raise ValueError(f"parameter {name} must be non-negative (dissipative), got {d.tolist()}")
        norms = np.linalg.norm(np.asarray(self.thruster_directions, dtype=np.float64), axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            raise ValueError(f"parameter thruster_directions must be unit vectors, got norms {norms.tolist()}")
        t_max = np.asarray(self.thrust_max, dtype=np.float64)
        t_min = np.asarray(self.thrust_min, dtype=np.float64)
        if np.any(t_max < 0) or np.any(t_min > 0) or np.any(t_min >= t_max):
            raise ValueError(
                "parameters thrust_min/thrust_max must be ordered thrust_min <= 0 <= thrust_max with "
                f"thrust_min < thrust_max, got thrust_min={t_min.tolist()}, thrust_max={t_max.tolist()}"
            )
        try:
            require_spd("mass matrix M = M_RB + M_A (mass, inertia, r_g, added_mass)", mass_matrix(self), 1e-6)
        except ValueError as exc:
            raise ValueError(f"parameters give an invalid {exc}") from None
        s = np.linalg.svd(np.asarray(allocation_matrix(self)), compute_uv=False)
        if s[-1] <= 1e-6 * s[0]:
            raise ValueError(
                "parameters thruster_positions/thruster_directions give an allocation matrix of rank "
                f"{int(np.sum(s > 1e-6 * s[0]))} < 6 (singular values {s.tolist()})"
            )


def _require_shape(name: str, value: Any, shape: tuple[int, ...]) -> None:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"parameter {name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"parameter {name} must be finite, got {a.tolist()}")


def bluerov2_heavy(water_density: float = marine.RHO_SEAWATER, gravity: float = marine.GRAVITY) -> ROVParams:
    """BlueROV2 Heavy (von Benzon et al. 2022, Table A1) in water of density [kg/m^3] and gravity [m/s^2].

    W = m g, B = rho g V with V = 0.0134 m^3. The default (sea water) equals ``ROVParams()``.
    """
    return ROVParams(W=MASS * gravity, B=water_density * gravity * DISPLACED_VOLUME)


# --- model terms --------------------------------------------------------------------------------------------


class ROVConstants(NamedTuple):
    """State-independent terms of the ROV model for one parameter set, effects applied
    (:func:`rov_constants`; computed once per call of :func:`rov_step` and reused in every RK4 stage)."""

    M_RB: Array  # (6, 6) rigid-body mass matrix about the CO (CG at r_g)
    M_A: Array  # (6, 6) added mass (diagonal)
    M_inv: Array  # (6, 6) (M_RB + M_A)^-1
    B_T: Array  # (6, 8) thrust allocation matrix
    d_lin: Array  # (6,) linear damping
    d_quad: Array  # (6,) quadratic damping
    W: Array  # N, weight
    B: Array  # N, buoyancy
    r_g: Array  # (3,) m, CG
    r_b: Array  # (3,) m, CB
    t_min: Array  # (8,) N
    t_max: Array  # (8,) N


def rov_constants(params: ROVParams, xp: Any = None) -> ROVConstants:
    """M, M^-1, B_T, damping vectors, W, B, r_g, r_b of ``params`` with the effects of ``params.effects``
    (buoyancy_offset, cg_offset, cb_offset, added_mass_scale, damping_*_scale) applied."""
    xp = namespace(params) if xp is None else xp
    eff = effects_of(params)
    M_RB, M_A, r_g, r_b = _mass_terms(params, xp)
    d_lin, d_quad = xp.asarray(params.damping_linear), xp.asarray(params.damping_quadratic)
    if "damping_linear_scale" in eff:
        d_lin = d_lin * eff["damping_linear_scale"]
    if "damping_quadratic_scale" in eff:
        d_quad = d_quad * eff["damping_quadratic_scale"]
    B = xp.asarray(params.B)
    if "buoyancy_offset" in eff:
        B = B + eff["buoyancy_offset"]
    return ROVConstants(M_RB, M_A, xp.linalg.inv(M_RB + M_A), _allocation_matrix(params, xp), d_lin, d_quad,
                        xp.asarray(params.W), B, r_g, r_b, xp.asarray(params.thrust_min),
                        xp.asarray(params.thrust_max))


def _mass_terms(params: Any, xp: Any) -> tuple[Array, Array, Array, Array]:
    """(M_RB, M_A, r_g, r_b) with the cg_offset, cb_offset and added_mass_scale effects applied."""
    return marine.effective_mass_terms(params.mass, params.r_g, params.r_b, params.inertia, params.added_mass, effects_of(params), xp,
                                       symmetrize=True)


def mass_matrix(params: ROVParams) -> Array:
    """Total mass matrix M = M_RB + M_A (6x6) about the CO [kg, kg m, kg m^2] (effects applied;
    :func:`sixdof.dynamics.marine.mass_matrix`)."""
    M_RB, M_A, _, _ = _mass_terms(params, namespace(params))
    return M_RB + M_A


def allocation_matrix(params: ROVParams) -> Array:
    """Thrust allocation matrix B_T (6x8): body wrench tau = B_T @ f for thruster forces f [N].

    Column i is ``[d_i; r_i x d_i]`` (force [N] and moment about the CO [N m] per newton of thrust).
    """
    return _allocation_matrix(params, namespace(params))


def _allocation_matrix(params: ROVParams, xp: Any) -> Array:
    d = xp.asarray(params.thruster_directions)
    r = xp.asarray(params.thruster_positions)
    return xp.concatenate([d, xp.cross(r, d)], axis=1).T


def saturate(f: Array, params: ROVParams) -> Array:
    """Clip each thruster force to ``[thrust_min_i, thrust_max_i]`` [N]."""
    xp = namespace(f, params)
    return xp.clip(f, xp.asarray(params.thrust_min), xp.asarray(params.thrust_max))


def thruster_forces(u: Array, params: ROVParams, consts: ROVConstants | None = None) -> Array:
    """Forces the thrusters deliver [N] (8) for commanded forces u: saturated to the thrust limits, then the
    actuator effects (dead band, thrust factors; :func:`~sixdof.dynamics.marine_effects.apply_actuator_effects`)."""
    xp = namespace(u, params)
    c = rov_constants(params, xp) if consts is None else consts
    return apply_actuator_effects(xp.clip(u, c.t_min, c.t_max), params)


def wrench_allocation(params: ROVParams) -> tuple[np.ndarray, np.ndarray]:
    """Onboard mixer of the nominal geometry, computed once with numpy: ``(pinv(B_T) (8, 6), wrench_max (6,))``,
    ``wrench_max[i]`` the largest symmetric wrench along axis i [N, N m] that no thruster limit cuts
    (the scale of a normalised wrench command)."""
    B = np.asarray(allocation_matrix(params), dtype=np.float64)
    P = np.linalg.pinv(B)
    t_max = np.asarray(params.thrust_max, dtype=np.float64)
    t_min = np.asarray(params.thrust_min, dtype=np.float64)

    def scale(col: np.ndarray) -> float:
        pos, neg = col > 1e-12, col < -1e-12
        r = np.where(pos, t_max / np.where(pos, col, 1.0), np.where(neg, t_min / np.where(neg, col, 1.0), np.inf))
        return float(r.min())

    w = np.array([min(scale(P[:, i]), scale(-P[:, i])) for i in range(6)])
    return P, w


def allocate(tau: Array, params: ROVParams) -> Array:
    """Thruster forces f (8) [N] for a desired body wrench tau (6) [N, N m] (FRD, about the CO).

    1. Unconstrained minimum-norm solution ``f* = pinv(B_T) tau`` (exact, since B_T has rank 6).
    2. If some ``f*_i`` exceeds its limit, the whole vector is scaled by the largest ``s in (0, 1]`` that
       brings every thruster within ``[thrust_min_i, thrust_max_i]``: ``f = s f*``. Then
       ``B_T f = s tau``, i.e. the wrench *direction* is kept and only its magnitude is reduced (a controller
       asking for more than the vehicle can give gets the largest feasible wrench along the same direction,
       rather than a clipped one that would add spurious moments).

    The nominal geometry and limits are used (thruster effects are unknown to a mixer).
    """
    tau = check_array("tau", tau, (6,))
    xp = namespace(tau, params)
    B_T = allocation_matrix(params)
    f = xp.linalg.pinv(B_T) @ tau
    t_max = xp.asarray(params.thrust_max)
    t_min = xp.asarray(params.thrust_min)
    safe = xp.where(f == 0, 1.0, f)
    ratio = xp.where(f > 0, t_max / safe, xp.where(f < 0, t_min / safe, xp.inf))
    s = xp.minimum(1.0, xp.min(ratio))
    return f * s


def command_to_thrust(command: Array, params: ROVParams, exponent: float = 1.0) -> Array:
    """Map normalised thruster commands in [-1, 1] to forces [N] (8).

    ``f = thrust_max |c|^p`` for c >= 0 and ``f = thrust_min |c|^p`` for c < 0 (commands outside [-1, 1]
    are clipped). ``exponent`` p = 1 is linear; p = 2 approximates the T200's roughly quadratic
    thrust-vs-command curve (propeller thrust ~ rpm^2) without its dead band.
    """
    command = check_array("command", command, (N_THRUSTERS,))
    xp = namespace(command, params)
    c = xp.clip(command, -1.0, 1.0)
    mag = xp.abs(c) ** exponent
    return xp.where(c >= 0, xp.asarray(params.thrust_max) * mag, xp.asarray(params.thrust_min) * mag)


def _derivative_consts(x: Array, tau: Array, c: ROVConstants, v_c: Array, a_c: Array) -> Array:
    """State derivative for the body wrench ``tau`` [N, N m] (thrust already allocated) and the total NED
    current v_c [m/s], a_c [m/s^2]: Fossen 2021 eq. 10.1 with 3.63, 6.43, 4.6 and 10.11, the same terms as
    :func:`sixdof.dynamics.marine.marine_derivative`, with M^-1 precomputed (:func:`_derivative_components`
    on the components of the vectors)."""
    xp = namespace(x, tau)
    if xp is np:
        out = _derivative_components(x.tolist(), tau.tolist(), c, v_c.tolist(), a_c.tolist(), _matvec_blas,
                                     _matvec_blas)
        return np.array(out, dtype=np.result_type(x, tau, c.M_inv))
    return xp.stack(_derivative_components([x[i] for i in range(13)], [tau[i] for i in range(6)], c,
                                           [v_c[i] for i in range(3)], [a_c[i] for i in range(3)],
                                           _matvec_written_out, _matvec_dot))


def _matvec_blas(M: Array, v: Vec) -> list:  # numpy: the BLAS rounding the pinned trajectories were written with
    return (M @ np.array(v)).tolist()


def _matvec_written_out(M: Any, v: Vec) -> list:  # JAX: row sums, elementwise over a vmapped batch
    return [sum((M[i][j] * v[j] for j in range(1, len(v))), M[i][0] * v[0]) for i in range(len(M))]


def _matvec_dot(M: Any, v: Vec) -> list:
    """JAX: M v as one dot of the stacked v. Used for M^-1 (rhs): as row sums, XLA:CPU made each of the six rows
    its own fusion that recomputed the whole right-hand side from the state (~710 instructions each, one HLO
    dump at N = 4096); the dot reads it once. In-process A/B against the row sums, ROVStationKeep-v0 vector
    step: 1.12x, 1.04x and 1.03x at N = 4096 (three runs), 1.04x / 1.06x at N = 1024, 1.13x at N = 64, the
    single JAX env 1.14x, and with ``randomize=`` (per-sub-env M^-1, a batched dot) 1.46x / 1.45x at
    N = 1024 / 4096."""
    xp = namespace(M, *v)
    r = M @ xp.stack(list(v))
    return [r[i] for i in range(len(v))]


def _derivative_components(s: Vec, tau: Vec, c: ROVConstants, v_c: Vec, a_c: Vec, matvec_: Any,
                           inverse_matvec_: Any) -> list:
    """:func:`_derivative_consts` on components: ``s`` (13), ``tau`` (6), ``v_c``, ``a_c`` (3) sequences of
    scalars (Python floats on numpy, 0-d or batched arrays on JAX); ``matvec_(M, v)`` for M_RB nu and
    ``inverse_matvec_`` for M^-1 rhs. Returns the 13 components of x_dot.

    Written on components because under ``vmap`` each one is then a contiguous vector over the batch: the
    vector form's 3- and 6-vector ``concatenate`` fusions recomputed their producers per element of the
    row-major (batch, 6) result (ROVStationKeep-v0 vector step against that form, in-process A/B: 1.01x-1.05x
    at N = 4096 in four runs, 1.07x-1.10x at N = 1024).
    Rotations use R(q) v = v + 2 w (e x v) + 2 e x (e x v) for q = [w, e]; C(nu) nu of Fossen's Theorem 3.2
    is [nu_2 x a; nu_1 x a + nu_2 x b] with [a; b] = M nu. ``M_A`` is diagonal (:func:`marine.mass_matrices`
    of the (6,) added masses), so M_A v is its diagonal times v: the same values as the full product."""
    w, e = s[3], s[4:7]
    nu1, nu2 = s[7:10], s[10:13]

    def rot(u: Vec) -> list:  # R(q) u (body -> NED)
        t = _cross(e, u)
        et = _cross(e, t)
        return [u[i] + 2.0 * (w * t[i] + et[i]) for i in range(3)]

    def rot_t(u: Vec) -> list:  # R(q)^T u (NED -> body)
        t = _cross(e, u)
        et = _cross(e, t)
        return [u[i] + 2.0 * (et[i] - w * t[i]) for i in range(3)]

    m_a = [c.M_A[i][i] for i in range(6)]
    v_cb = rot_t(v_c)
    v_cb_dot = [a - b for a, b in zip(rot_t(a_c), _cross(nu2, v_cb))]
    nu_r1 = [a - b for a, b in zip(nu1, v_cb)]
    nu_r = nu_r1 + list(nu2)
    ab = matvec_(c.M_RB, list(nu1) + list(nu2))
    c_rb = list(_cross(nu2, ab[0:3])) + [p + q for p, q in zip(_cross(nu1, ab[0:3]), _cross(nu2, ab[3:6]))]
    ab = [m_a[i] * nu_r[i] for i in range(6)]
    c_a = list(_cross(nu2, ab[0:3])) + [p + q for p, q in zip(_cross(nu_r1, ab[0:3]), _cross(nu2, ab[3:6]))]
    damping = [(c.d_lin[i] + c.d_quad[i] * abs(nu_r[i])) * nu_r[i] for i in range(6)]
    down = rot_t((0.0, 0.0, 1.0))
    r_g, r_b = [c.r_g[i] for i in range(3)], [c.r_b[i] for i in range(3)]
    moment = [p - q for p, q in zip(_cross(r_g, [c.W * d for d in down]), _cross(r_b, [c.B * d for d in down]))]
    g_eta = [-((c.W - c.B) * d) for d in down] + [-m for m in moment]
    cur = [m_a[i] * v_cb_dot[i] for i in range(3)]  # M_A nu_c_dot (angular part of nu_c is zero)
    rhs = [tau[i] - c_rb[i] - c_a[i] - damping[i] - g_eta[i] + (cur[i] if i < 3 else 0.0) for i in range(6)]
    nu_dot = inverse_matvec_(c.M_inv, rhs)
    return rot(nu1) + list(quat_derivative_components(s[3:7], nu2)) + list(nu_dot)


def _check_inputs(x: Array, u: Array, v_c_n: Array | None, a_c_n: Array | None,
                  check: bool = True) -> tuple[Array, ...]:
    return marine.check_inputs(x, u, v_c_n, a_c_n, CONTROL_SIZE, check)


def rov_forces(
    x: Array, u: Array, params: ROVParams, v_c_n: Array | None = None, a_c_n: Array | None = None
) -> dict[str, Array]:
    """Diagnostic terms of the equations of motion (body FRD, 6-vectors [N, N m] unless noted), effects applied.

    Keys: ``thrust`` (8, delivered forces [N]: saturated, dead band, thrust factors), ``tau`` (B_T f),
    ``coriolis_rb`` (C_RB(nu) nu), ``coriolis_a`` (C_A(nu_r) nu_r), ``damping`` (D(nu_r) nu_r), ``restoring``
    (g(eta)), ``current_inertia`` (M_A nu_c_dot), ``nu_c``/``nu_r`` (6, current and relative velocity [m/s,
    rad/s]), ``nu_dot`` (6) and ``M`` (6x6). Sign convention: ``M nu_dot = tau - coriolis_rb - coriolis_a -
    damping - restoring + current_inertia``. ``v_c_n`` excludes the ``current_ned`` effect (added here).
    """
    x, u, v_c_n, a_c_n = _check_inputs(x, u, v_c_n, a_c_n)
    xp = namespace(x, u, params, v_c_n, a_c_n)
    c = rov_constants(params, xp)
    q = x[3:7]
    nu = x[7:13]
    nu_c, nu_c_dot = marine.current_in_body(q, nu[3:], with_current_offset(v_c_n, params), a_c_n)
    nu_r = nu - nu_c
    f = thruster_forces(u, params, c)
    tau = c.B_T @ f
    damping = (c.d_lin + c.d_quad * xp.abs(nu_r)) * nu_r
    restoring = marine.restoring_forces(q, c.W, c.B, c.r_g, c.r_b)
    c_rb = marine.coriolis_from_mass(c.M_RB, nu) @ nu
    c_a = marine.coriolis_from_mass(c.M_A, nu_r) @ nu_r
    cur = c.M_A @ nu_c_dot
    rhs = tau - c_rb - c_a - damping - restoring + cur
    M = c.M_RB + c.M_A
    return {
        "thrust": f,
        "tau": tau,
        "coriolis_rb": c_rb,
        "coriolis_a": c_a,
        "damping": damping,
        "restoring": restoring,
        "current_inertia": cur,
        "nu_c": nu_c,
        "nu_r": nu_r,
        "nu_dot": xp.linalg.solve(M, rhs),
        "M": M,
    }


def rov_derivative(
    x: Array, u: Array, params: ROVParams, v_c_n: Array | None = None, a_c_n: Array | None = None,
    consts: ROVConstants | None = None,
) -> Array:
    """State derivative (13) for commanded thruster forces u (8) [N] and an NED current v_c_n [m/s] (3),
    a_c_n [m/s^2] (``None`` = still water), with the effects of ``params.effects``.

    The forces are saturated to the thrust limits, then the actuator effects act; the ``current_ned`` effect
    is added to v_c_n. ``consts``: :func:`rov_constants` of ``params``, if the caller has them.
    """
    x, u, v_c_n, a_c_n = _check_inputs(x, u, v_c_n, a_c_n)
    xp = namespace(x, u, params, v_c_n, a_c_n)
    c = rov_constants(params, xp) if consts is None else consts
    tau = c.B_T @ thruster_forces(u, params, c)
    return _derivative_consts(x, tau, c, with_current_offset(v_c_n, params), a_c_n)


def rov_step(
    x: Array,
    u: Array,
    params: ROVParams,
    dt: float,
    v_c_n: Array | None = None,
    a_c_n: Array | None = None,
    substeps: int = 1,
    consts: ROVConstants | None = None,
    check: bool = True,
    u_mid: Array | None = None,
    u_end: Array | None = None,
) -> Array:
    """Advance the 13-state by dt [s] with RK4 (``substeps`` equal steps), thrust u [N] and current held, or
    with thrusts that vary over the step: ``u_mid`` / ``u_end`` are the thrusts at t + dt/2 and t + dt (``u`` at
    t; one substep), e.g. the thruster lags' exact outputs at the RK4 stage times.

    Effects of ``params.effects`` act as in :func:`rov_derivative`. The constants (:func:`rov_constants`,
    or ``consts``) and the thrust wrench are computed once and reused in every stage and substep; under JAX
    the substeps are a ``lax.fori_loop`` (:func:`marine.fori`) and the RK4 stages traced as copies. The
    quaternion is renormalised after each step. ``check=False`` skips the input validation (for callers such as
    the envs that detect divergence themselves). ``DEFAULT_DT`` = 0.02 s is the recommended step.
    """
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an int >= 1, got {substeps!r}")
    x, u, v_c_n, a_c_n = _check_inputs(x, u, v_c_n, a_c_n, check)
    if check and isinstance(dt, (int, float)) and not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    varying = marine.stage_controls(u_mid, u_end, u, substeps, int(np.shape(u)[0]), check)
    xp = namespace(x, u, params, v_c_n, a_c_n)
    c = rov_constants(params, xp) if consts is None else consts

    def wrench(f: Array) -> Array:  # B_T f; under JAX a sum of columns, not a batched dot (ROV env at N = 4096: 1.04x)
        return matvec(c.B_T, thruster_forces(f, params, c))

    tau = wrench(u)  # zero-order hold over the step (or the wrench at t)
    args = (tau, c, with_current_offset(v_c_n, params), a_c_n)
    mid = end = None
    if varying is not None:
        mid, end = (wrench(varying[0]),) + args[1:], (wrench(varying[1]),) + args[1:]
    h = dt / substeps

    def sub(j: Any, y: Array) -> Array:
        return marine.normalize_state(marine.rk4(_derivative_consts, y, h, args, xp, args_mid=mid, args_end=end))

    return marine.fori(int(substeps), sub, x, xp)
