"""Quadcopter rigid-body model (Newton-Euler, unit-quaternion attitude), written once for numpy and JAX.

Frames: ENU world (z up, gravity along -z_w), FLU body (x forward, y left, z up; the Crazyflie's frames).

State (13)::

    x = [p (3, m, world), v (3, m/s, world), q (4, scalar first, body -> world), omega (3, rad/s, body)]

Input: rotor angular speeds ``w`` (4,) [rad/s] in motor order; negative entries are clipped to 0 (the motor
lag and speed limits belong to the actuator model, :mod:`sixdof.dynamics.actuators`).

Equations of motion (Newton-Euler about the CG as in Mahony, Kumar & Corke, "Multirotor Aerial Vehicles",
IEEE Robotics & Automation Magazine 2012; drag after Förster 2015 and RotorS ``gazebo_motor_model``)::

    p_dot     = v
    m v_dot   = R(q) (F_rotor + F_drag) + m [0, 0, -g] + f_ext_world
    q_dot     = 1/2 q ⊗ [0, omega]
    J w_dot   = tau_rotor - omega x (J omega) - omega x [0, 0, J_r sum_i s_i w_i] + tau_ext_body

    [T, tau_rotor] = sigma A w^2,      F_rotor = [0, 0, T]                    (see :mod:`.mixer`)
    v_r       = R^T (v - v_wind)                                                (air-relative, body)
    F_drag    = -sigma sum_i(w_i) [k_dxy v_r,x, k_dxy v_r,y, k_dz v_r,z]        (rotor / induced drag)
                -sigma c_body ⊙ |v_r| ⊙ v_r                                    (quadratic body drag)
    sigma     = rho(h) / rho0,   h = ground_altitude + p_z                     (ISA troposphere)

Identifiable effects (``params.effects``, see :mod:`.quad_effects`): thrust-stage factors ``s_i`` (rotor
thrust factor, battery voltage ``(V / v_ref)^beta``, ground effect) multiply ``w_i^2`` in the allocation, i.e.
rotor i's thrust and drag torque; wrench-stage terms (CoM offset, linear drag, rotor drag moment, external
force/torque) add to F_drag, f_ext_world and tau_ext_body. Absent effects compile away.

sigma scales every aerodynamic term (thrust, rotor torque, both drag terms) because each is proportional to
air density (momentum / blade-element theory: T = C_T rho n^2 D^4, Q = C_Q rho n^2 D^5); set
``isa_density=False`` for sigma = 1. The gyroscopic term uses the rotor angular momentum (spin s_i = +1 for a
counter-clockwise rotor seen from above); the reaction torque of rotor *acceleration*
(J_r sum s_i w_dot_i) is not modelled because w_dot is owned by the actuator model. Rotor drag acts at the CG
(the rolling/flapping moment of the rotors is the ``rotor_drag_moment`` effect). The angular acceleration solves J
w_dot = tau with closed-form 3x3 LU factors computed once per call (no LAPACK call in the step).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import numpy as np

from sixdof.dynamics.atmosphere import H_MIN, H_TROPOPAUSE, air_density, density_ratio
from sixdof.dynamics.backend import Array, check_array, is_tracer, namespace, stack
from sixdof.dynamics.effects import make_effects
from sixdof.dynamics.integrators import integrate
from sixdof.dynamics.mixer import (
    CRAZYFLIE_FIRMWARE_TORQUE_SIGNS,
    DEFAULT_ROTOR_ORDER,
    LAYOUT_DIRECTIONS,
    allocation_matrix,
    check_layout,
    crazyflie_firmware_mixer,
    mixer_matrix,
    rotor_positions,
    rotor_speeds_from_wrench,
)
from sixdof.dynamics.quad_effects import (
    QUAD_EFFECTS,
    THRUST_STAGE,
    WRENCH_STAGE,
    _effect_wrench,
    _thrust_scale,
    effect_wrench,
    has_stage,
    rotor_thrust_scale,
    rotor_thrusts,
)
from sixdof.dynamics.params import (
    array_field,
    params_dataclass,
    require_nonnegative,
    require_positive,
    require_spd,
    static_field,
)
from sixdof.dynamics.rotations import euler_to_quat, quat_derivative_components, quat_normalize


__all__ = [
    "STATE_SIZE",
    "POS",
    "VEL",
    "QUAT",
    "OMEGA",
    "QuadParams",
    "QUAD_EFFECTS",
    "CF_PWM_TO_RPM",
    "CF_ROTOR_RADIUS",
    "CF_V_REF",
    "crazyflie_pwm_to_speed",
    "crazyflie_speed_to_pwm",
    "rotor_thrust_scale",
    "rotor_thrusts",
    "effect_wrench",
    "crazyflie",
    "iris",
    "air_density",
    "allocation_matrix",
    "mixer_matrix",
    "rotor_positions",
    "rotor_speeds_from_wrench",
    "crazyflie_firmware_mixer",
    "CRAZYFLIE_FIRMWARE_TORQUE_SIGNS",
    "LAYOUT_DIRECTIONS",
    "DEFAULT_ROTOR_ORDER",
    "hover_rotor_speed",
    "rotor_wrench",
    "drag_force_body",
    "gyroscopic_torque",
    "quad_derivative",
    "quad_step",
    "normalize_state",
    "make_state",
]

STATE_SIZE = 13
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)

_RAD_S_PER_RPM = 2.0 * math.pi / 60.0
_PER_RPM2 = 1.0 / _RAD_S_PER_RPM**2  # converts N/rpm^2 -> N/(rad/s)^2

# ---------------------------------------------------------------------------------------------------------
# Crazyflie 2.x (brushed, stock 45 mm props). Sources:
#   [F15] J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter", BSc thesis, ETH Zurich
#         (IDSC), 2015. Thrust C_T = 3.1582e-10 N/rpm^2; torque/thrust ratio 0.005964552 m (torque =
#         0.005964552 T + 1.563383e-5); rpm = 0.2685 PWM + 4070.3; inertia matrix; drag coefficients
#         K_xy = 9.1785e-7, K_z = 10.311e-7 kg/rad (as transcribed in gym-pybullet-drones cf2x.urdf).
#   [LL16] C. Luis, J. Le Ny, "Design of a Trajectory Tracking Controller for a Nanoquadcopter",
#         arXiv:1608.05786, 2016 (Crazyflie 2.0 model built on the [F15] identification). The [F15] inertia
#         diagonal is also used, citing [F15], in Crazyflie firmware geometric controllers.
#   [BC] Bitcraze Crazyflie 2.1 datasheet: take-off weight 27 g (up to ~33 g with decks/markers),
#         92 mm motor-to-motor diagonal -> 46 mm arm.
#   [SIMCF] sim_cf crazyflie.xacro (Crazyflie firmware SITL on RotorS): rotor time constants up/down
#         0.0125 / 0.025 s, rotor cuboid 0.75 g, radius 22.5 mm.
#   Firmware: physical_constants.h GRAVITY 9.81 m/s^2.
# ---------------------------------------------------------------------------------------------------------
_CF_INERTIA = np.array(
    [
        [16.571710, 0.830806, 0.718277],
        [0.830806, 16.655602, 1.800197],
        [0.718277, 1.800197, 29.261652],
    ]
) * 1e-6  # kg m^2 [F15 ch. 2]
_CF_K_T = 3.1582e-10 * _PER_RPM2  # N/(rad/s)^2 = 2.880e-8 [F15]
# k_Q/k_T = 0.005964552 m [F15 torque-vs-thrust fit; used by the stock firmware power_distribution]. [F15]'s
# rpm-based C_D = 7.9379e-12 N m/rpm^2 would give 0.0251 m, i.e. C_Q/C_T ~ 0.55 for D = 46 mm, implausible
# for a propeller (typically 0.05-0.15), so the thrust-ratio value is used.
_CF_K_Q = 0.005964552 * _CF_K_T  # N m/(rad/s)^2 = 1.718e-10
#: Crazyflie 2.0 motor map rpm = a PWM + b (PWM 0..65535), (a, b) [F15]; see crazyflie_pwm_to_speed.
CF_PWM_TO_RPM = (0.2685, 4070.3)
CF_ROTOR_RADIUS = 0.0225  # m, Crazyflie rotor radius [SIMCF]
CF_V_REF = 3.7  # V, one LiPo cell at its nominal voltage: reference of the battery-thrust effect
_CF_W_MAX = (CF_PWM_TO_RPM[0] * 65535.0 + CF_PWM_TO_RPM[1]) * _RAD_S_PER_RPM  # rad/s = 2269 (21666 rpm) [F15]
_CF_J_R = (0.00075 / 12.0) * (4.0 * 0.0225**2 + 0.006**2)  # kg m^2 = 1.29e-7, rotor cuboid [SIMCF]


@params_dataclass
class QuadParams:
    """Quadcopter parameters (SI units, FLU body). Defaults are the Crazyflie 2.x (see :func:`crazyflie`)."""

    mass: float = 0.027  # kg, take-off weight [BC] (27-33 g depending on decks/markers)
    inertia: np.ndarray = array_field(_CF_INERTIA)  # kg m^2 about the CG, FLU [F15]
    arm_length: float = 0.046  # m, CG to rotor axis (92 mm diagonal / 2) [BC]
    k_T: float = _CF_K_T  # N/(rad/s)^2, rotor thrust T_i = k_T w_i^2 at sea level [F15]
    k_Q: float = _CF_K_Q  # N m/(rad/s)^2, rotor drag torque Q_i = k_Q w_i^2 at sea level [F15]
    J_r: float = _CF_J_R  # kg m^2, rotor (prop + motor bell) inertia about its axis [SIMCF]
    k_drag_xy: float = 9.1785e-7  # kg/rad = N/((m/s)(rad/s)), rotor drag in the rotor plane [F15]
    k_drag_z: float = 10.311e-7  # kg/rad, rotor drag along z_b [F15]
    body_drag: np.ndarray = array_field([0.0, 0.0, 0.0])  # kg/m, 1/2 rho0 C_D A per body axis; not identified
    w_min: float = 0.0  # rad/s, slowest commanded rotor speed
    w_max: float = _CF_W_MAX  # rad/s, full-PWM rotor speed [F15]
    motor_tau: float = 0.025  # s, first-order motor time constant (spin-down value of [SIMCF]; used by actuators)
    motor_tau_up: float = 0.0125  # s, faster spin-up time constant for an asymmetric lag [SIMCF]
    gravity: float = 9.81  # m/s^2, Crazyflie firmware GRAVITY
    ground_altitude: float = 0.0  # m above MSL of the world origin (z_w = 0), for the ISA density
    rotor_xy: np.ndarray = array_field(np.zeros((4, 2)))  # m, rotor (x, y) in FLU; used only by layout "custom"
    layout: str = static_field("x")  # "x", "+" or "custom"
    rotor_order: tuple = static_field(("FR", "BR", "BL", "FL"))  # motor 1..4 positions (Crazyflie M1..M4)
    spin: tuple = static_field((1.0, -1.0, 1.0, -1.0))  # +1 CCW / -1 CW seen from above; CF: M1, M3 CCW
    v_ref: float = CF_V_REF  # V, reference battery voltage of the nominal thrust map (battery_exponent effect)
    rotor_radius: float = CF_ROTOR_RADIUS  # m, rotor radius R of the ground effect [SIMCF]
    effects: dict = dataclasses.field(default_factory=dict)  # name -> array, see quad_effects.QUAD_EFFECTS
    isa_density: bool = static_field(True)  # scale aerodynamics by rho(h)/rho0 (False: sigma = 1)
    name: str = static_field("crazyflie")

    def __post_init__(self) -> None:
        object.__setattr__(self, "effects", make_effects(QUAD_EFFECTS, self.effects))
        # JSON round trips (params.to_dict / from_dict) turn the static tuples into lists; keep them hashable.
        object.__setattr__(self, "rotor_order", tuple(self.rotor_order))
        try:
            object.__setattr__(self, "spin", tuple(float(s) for s in self.spin))
        except (TypeError, ValueError):
            raise ValueError(
                f"parameter spin must be 4 entries of +1 (CCW from above) or -1 (CW), got {self.spin!r}"
            ) from None

    def validate(self) -> None:
        require_positive("mass", self.mass, "kg")
        inertia = np.asarray(self.inertia, dtype=np.float64)
        if inertia.shape != (3, 3):
            raise ValueError(f"parameter inertia must be a 3x3 matrix [kg m^2], got shape {inertia.shape}")
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
            raise ValueError("parameter inertia must be symmetric")
        require_spd("inertia", inertia)
        require_positive("arm_length", self.arm_length, "m")
        require_positive("k_T", self.k_T, "N/(rad/s)^2")
        require_positive("k_Q", self.k_Q, "N m/(rad/s)^2")
        require_nonnegative("J_r", self.J_r, "kg m^2")
        require_nonnegative("k_drag_xy", self.k_drag_xy, "kg/rad")
        require_nonnegative("k_drag_z", self.k_drag_z, "kg/rad")
        body_drag = np.asarray(self.body_drag, dtype=np.float64)
        if body_drag.shape != (3,):
            raise ValueError(f"parameter body_drag must have shape (3,) [kg/m], got {body_drag.shape}")
        require_nonnegative("body_drag", body_drag, "kg/m")
        require_nonnegative("w_min", self.w_min, "rad/s")
        require_positive("w_max", self.w_max, "rad/s")
        if not float(self.w_max) > float(self.w_min):
            raise ValueError(
                f"parameter w_max ({float(self.w_max):g}) must exceed w_min ({float(self.w_min):g}) [rad/s]"
            )
        require_positive("motor_tau", self.motor_tau, "s")
        require_positive("motor_tau_up", self.motor_tau_up, "s")
        require_nonnegative("gravity", self.gravity, "m/s^2")
        h0 = float(self.ground_altitude)
        if not (math.isfinite(h0) and H_MIN <= h0 <= H_TROPOPAUSE):
            raise ValueError(
                f"parameter ground_altitude must lie in the ISA troposphere [{H_MIN:g}, {H_TROPOPAUSE:g}] m, got {h0:g}"
            )
        require_positive("v_ref", self.v_ref, "V")
        require_positive("rotor_radius", self.rotor_radius, "m")
        QUAD_EFFECTS.check(self.effects)
        for name in ("thrust_factor", "ground_effect_gain"):
            value = self.effects.get(name)
            if value is not None and not is_tracer(value) and type(value) is not object:
                require_nonnegative(f"effects.{name}", value)
        check_layout(self.layout, self.rotor_order, self.spin, self.rotor_xy)
        A = np.asarray(allocation_matrix(self), dtype=np.float64)
        scaled = A / np.linalg.norm(A, axis=1, keepdims=True)  # row scaling: N vs N m
        if not np.all(np.isfinite(scaled)) or np.linalg.cond(scaled) > 1e8:
            raise ValueError(
                f"rotor geometry (layout {self.layout!r}, rotor_order, rotor_xy) and spin {self.spin!r} give a "
                "singular allocation matrix: thrust, roll, pitch and yaw cannot be controlled independently"
            )


def crazyflie(**overrides: Any) -> QuadParams:
    """Bitcraze Crazyflie 2.x with stock brushed motors; values and sources listed on :class:`QuadParams`.

    X layout, motors M1 front-right, M2 back-right, M3 back-left, M4 front-left; M1/M3 CCW, M2/M4 CW.
    Keyword overrides are applied with validation (e.g. ``crazyflie(mass=0.033)``).
    """
    return dataclasses.replace(QuadParams(), **overrides)


# ---------------------------------------------------------------------------------------------------------
# 3DR Iris, [RS] RotorS simulator rotors_description/urdf/iris.xacro (ethz-asl/rotors_simulator), with the
# rotor model of gazebo_motor_model.cpp. Motor order of the xacro (= PX4 quad-x): 0 front-right (ccw),
# 1 back-left (ccw), 2 front-left (cw), 3 back-right (cw); arms x 0.13 m, y 0.22 m front / 0.20 m back.
# ---------------------------------------------------------------------------------------------------------
_IRIS_K_T = 8.54858e-06  # N/(rad/s)^2, motor_constant [RS]
_IRIS_ROTOR_XY = np.array([[0.13, -0.22], [-0.13, 0.20], [0.13, 0.22], [-0.13, -0.20]])  # m [RS]


def iris(**overrides: Any) -> QuadParams:
    """3DR Iris as modelled by RotorS ``iris.xacro`` (rotor inertia without Gazebo's slowdown factor)."""
    base = QuadParams(
        mass=1.5,  # kg, base_link mass [RS] (the four 5 g rotor links are lumped in; Gazebo total 1.52 kg)
        inertia=np.diag([0.0347563, 0.0458929, 0.0977]),  # kg m^2 [RS]
        arm_length=float(np.mean(np.hypot(_IRIS_ROTOR_XY[:, 0], _IRIS_ROTOR_XY[:, 1]))),  # m, mean, informative
        k_T=_IRIS_K_T,
        k_Q=0.016 * _IRIS_K_T,  # N m/(rad/s)^2, moment_constant 0.016 m times motor_constant [RS]
        J_r=(0.005 / 12.0) * (4.0 * 0.1**2 + 0.015**2),  # kg m^2 = 1.68e-5, rotor cuboid 5 g, r = 0.1 m [RS]
        k_drag_xy=8.06428e-05,  # kg/rad, rotor_drag_coefficient (drag = -|w| c v_perp per rotor) [RS]
        k_drag_z=0.0,  # RotorS applies rotor drag only perpendicular to the rotor axis [RS]
        body_drag=np.zeros(3),  # RotorS has no body drag
        w_min=0.0,
        w_max=838.0,  # rad/s, max_rot_velocity [RS]
        motor_tau=0.025,  # s, time_constant_down [RS]
        motor_tau_up=0.0125,  # s, time_constant_up [RS]
        gravity=9.81,
        rotor_xy=_IRIS_ROTOR_XY,
        layout="custom",
        rotor_order=("FR", "BL", "FL", "BR"),  # informative only for layout "custom"
        spin=(1.0, 1.0, -1.0, -1.0),  # ccw, ccw, cw, cw [RS]
        v_ref=11.1,  # V, 3S LiPo nominal (3 x 3.7 V)
        rotor_radius=0.12,  # m, ground-effect rotor radius: 3DR Iris 10 x 4.7 in propellers (R = 0.127 m), rounded
        name="iris",
    )
    return dataclasses.replace(base, **overrides)


# ---------------------------------------------------------------------------------------------------------
# Physics
# ---------------------------------------------------------------------------------------------------------
def _sigma(params: QuadParams, altitude: Array) -> Array:
    if not params.isa_density:
        return 1.0
    return density_ratio(altitude)


def _spin(xp, params: QuadParams) -> Array:
    return xp.asarray(np.asarray(params.spin, dtype=np.float64))


# The model is written on components (tuples of scalars per vehicle): under ``jax.vmap`` every component is one
# contiguous (N,) array, so the batched step is a few wide elementwise kernels instead of many stacks,
# concatenations and strided 3-vector slices (2x faster physics at N = 4096, ``benchmarks/physics.py``).
Vec = tuple  # tuple of scalar (or batched (N,)) arrays: the components of a vector


def _components(a: Array, n: int) -> Vec:
    return tuple(a[i] for i in range(n))


def _rotmat(q: Vec) -> Vec:
    """R(q) body -> world (Fossen eq. 2.72) as 9 entries, row-major (same formula as rotations.quat_to_rotmat)."""
    w, a, b, c = q
    return (
        1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w),
        2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w),
        2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b),
    )


def _drag_body(xp, vb: Vec, wsum: Array, params: QuadParams, sigma: Array) -> Vec:
    """sigma (-sum(w) [k_xy v_x, k_xy v_y, k_z v_z] - c_body ⊙ |v| ⊙ v) [N, FLU] of the air-relative v_b."""
    k = (params.k_drag_xy, params.k_drag_xy, params.k_drag_z)
    cb = xp.asarray(params.body_drag)
    return tuple(sigma * (-wsum * (k[i] * vb[i]) + (-cb[i]) * xp.abs(vb[i]) * vb[i]) for i in range(3))


def _gyro(om: Vec, h: Array) -> Vec:
    """-omega x [0, 0, h] for rotor angular momentum h [N m s] along +z_b."""
    return (-h * om[1], h * om[0], 0.0 * h)


def hover_rotor_speed(params: QuadParams, altitude: Array = 0.0) -> Array:
    """Equal-rotor hover speed sqrt(m g / (4 k_T sigma(h))) [rad/s] at ISA altitude ``altitude`` [m MSL].

    Exact for layouts whose rotor centroid is the CG (x, +, Iris); otherwise use
    ``rotor_speeds_from_wrench(m g, 0, params, altitude)``.
    """
    xp = namespace(params, altitude)
    return xp.sqrt(params.mass * params.gravity / (4.0 * params.k_T * _sigma(params, altitude)))


def rotor_wrench(w: Array, params: QuadParams, altitude: Array = 0.0) -> Array:
    """Nominal ``[T, tau_x, tau_y, tau_z]`` (N, N m, FLU) of rotor speeds ``w`` (4,) [rad/s] at ISA ``altitude``
    [m MSL], without ``params.effects`` (per-rotor thrusts with effects: :func:`rotor_thrusts`)."""
    w = check_array("w", w, (4,))
    xp = namespace(w, params, altitude)
    wc = xp.maximum(w, 0.0)
    return _sigma(params, altitude) * (allocation_matrix(params) @ (wc * wc))


def drag_force_body(v_rel_body: Array, w: Array, params: QuadParams, altitude: Array = 0.0) -> Array:
    """Aerodynamic drag (3,) [N, FLU] for air-relative body velocity ``v_rel_body`` [m/s] and rotor speeds w."""
    vb = check_array("v_rel_body", v_rel_body, (3,))
    w = check_array("w", w, (4,))
    xp = namespace(vb, w, params, altitude)
    return stack(xp, _drag_body(xp, _components(vb, 3), xp.sum(xp.maximum(w, 0.0)), params,
                                _sigma(params, altitude)))


def gyroscopic_torque(omega: Array, w: Array, params: QuadParams) -> Array:
    """Rotor gyroscopic torque -omega x [0, 0, J_r sum_i s_i w_i] (3,) [N m, FLU]."""
    om = check_array("omega", omega, (3,))
    w = check_array("w", w, (4,))
    xp = namespace(om, w, params)
    return stack(xp, _gyro(_components(om, 3), params.J_r * xp.sum(_spin(xp, params) * xp.maximum(w, 0.0))))


def _lu3(J: Array) -> tuple:
    """LU factors of the 3x3 inertia without pivoting (Doolittle; stable for SPD J), no LAPACK call.

    For a diagonally dominant J this is the factorisation LAPACK ``getrf`` finds, and :func:`_lu3_solve`
    repeats ``getrs``' operation order, so the result equals ``linalg.solve(J, b)`` to the last bit."""
    a00, a01, a02 = J[0, 0], J[0, 1], J[0, 2]
    l10, l20 = J[1, 0] / a00, J[2, 0] / a00
    u11, u12 = J[1, 1] - l10 * a01, J[1, 2] - l10 * a02
    l21 = (J[2, 1] - l20 * a01) / u11
    u22 = (J[2, 2] - l20 * a02) - l21 * u12
    return a00, a01, a02, l10, l20, u11, u12, l21, u22


def _lu3_solve(lu: tuple, b: Vec) -> Vec:
    """x with J x = b from the factors of :func:`_lu3` (forward, then back substitution)."""
    a00, a01, a02, l10, l20, u11, u12, l21, u22 = lu
    y1 = b[1] - l10 * b[0]
    x2 = ((b[2] - l20 * b[0]) - l21 * y1) / u22
    x1 = (y1 - u12 * x2) / u11
    x0 = (b[0] - a02 * x2 - a01 * x1) / a00
    return x0, x1, x2


class _Held:
    """What stays constant over one :func:`quad_step` call (zero-order hold): inputs and their derived terms."""

    def __init__(self, xp: Any, w: Array, params: QuadParams, wind_world: Array | None, f_ext_world: Array | None,
                 tau_ext_body: Array | None, vbat: Array | None):
        self.A = allocation_matrix(params)
        self.J = xp.asarray(params.inertia)
        self.J_lu = _lu3(self.J)
        self._set_speeds(xp, w, params)
        self.wind = None if wind_world is None else _components(wind_world, 3)
        self.f_ext = None if f_ext_world is None else _components(f_ext_world, 3)
        self.tau_ext = None if tau_ext_body is None else _components(tau_ext_body, 3)
        self.vbat = vbat
        self.effects = bool(getattr(params, "effects", None))

    def _set_speeds(self, xp: Any, w: Array, params: QuadParams) -> None:
        wc = xp.maximum(w, 0.0)
        self.w2 = wc * wc
        # without thrust-stage effects A w^2 does not depend on the state: once per call, not per RK4 stage
        self.Aw2 = None if has_stage(params, THRUST_STAGE) else _components(self.A @ self.w2, 4)
        self.wsum = xp.sum(wc)
        self.h_rotor = params.J_r * xp.sum(_spin(xp, params) * wc)

    def with_speeds(self, xp: Any, w: Array, params: QuadParams) -> "_Held":
        """A copy holding the rotor speeds ``w`` (4,) [rad/s] instead (the other inputs and J's factors shared)."""
        other = copy.copy(self)
        other._set_speeds(xp, w, params)
        return other


def _matvec(xp: Any, M: Any, u: Vec, transpose: bool = False) -> Vec:
    """M u (or M^T u) for a 3x3 ``M`` given as an array or as 9 row-major entries. numpy: one BLAS matmul, the
    rounding of the vector formulation the trajectories in tests/data were pinned with (BLAS fuses
    multiply-adds); otherwise written out, so a batch stays elementwise."""
    if xp is np:
        m = np.reshape(np.array(M), (3, 3))
        return tuple((m.T if transpose else m) @ np.array(u))
    if not isinstance(M, tuple):
        M = tuple(M[i, j] for i in range(3) for j in range(3))
    if transpose:
        return tuple(M[i] * u[0] + M[3 + i] * u[1] + M[6 + i] * u[2] for i in range(3))
    return tuple(M[3 * i] * u[0] + M[3 * i + 1] * u[1] + M[3 * i + 2] * u[2] for i in range(3))


def _add(a: Vec, b: Any) -> Vec:
    return a if b is None else tuple(a[i] + b[i] for i in range(len(a)))


def _derivative(s: Vec, held: _Held, params: QuadParams, xp: Any) -> Vec:
    """Unchecked state derivative on components (13-tuple in, 13-tuple out); ``held`` = the inputs of this
    step. Effects in ``params.effects`` are applied here (only the keys present)."""
    v, q, om = s[3:6], s[6:10], s[10:13]
    R = _rotmat(q)
    sigma = _sigma(params, params.ground_altitude + s[2])
    x = stack(xp, list(s)) if held.effects else None  # the (13,) state the effect terms take
    w2, Aw2 = held.w2, held.Aw2
    if Aw2 is None:
        scale = _thrust_scale(xp, x, params, held.vbat)  # thrust-stage effects: factor on each rotor's w^2
        w2 = w2 if scale is None else scale * w2
        Aw2 = _components(held.A @ w2, 4)
    T, tx, ty, tz = (sigma * a for a in Aw2)
    u = v if held.wind is None else tuple(v[i] - held.wind[i] for i in range(3))
    vb = _matvec(xp, R, u, transpose=True)  # R^T (v - v_wind)
    f_body = _drag_body(xp, vb, held.wsum, params, sigma)
    fw_eff = tau_eff = None
    if has_stage(params, WRENCH_STAGE):  # wrench-stage effects
        fw_eff, fb_eff, tau_eff = _effect_wrench(xp, x, (sigma * params.k_T) * w2, stack(xp, list(vb)), params)
        f_body = _add(f_body, fb_eff)
    f_world = tuple(f + R[3 * i + 2] * T for i, f in enumerate(_matvec(xp, R, f_body)))
    f_world = _add(_add(f_world, fw_eff), held.f_ext)
    m, g = params.mass, params.gravity
    v_dot = (f_world[0] / m, f_world[1] / m, f_world[2] / m - g)
    Jom = _matvec(xp, held.J, om)
    om_x_Jom = (om[1] * Jom[2] - om[2] * Jom[1], om[2] * Jom[0] - om[0] * Jom[2], om[0] * Jom[1] - om[1] * Jom[0])
    gyro = _gyro(om, held.h_rotor)
    torque = tuple(tau - c + gy for tau, c, gy in zip((tx, ty, tz), om_x_Jom, gyro))
    torque = _add(_add(torque, tau_eff), held.tau_ext)
    return v + v_dot + quat_derivative_components(q, om) + _lu3_solve(held.J_lu, torque)


def _check_inputs(x, w, wind_world, f_ext_world, tau_ext_body, vbat=None):
    x = check_array("x", x, (STATE_SIZE,))
    w = check_array("w", w, (4,))
    if wind_world is not None:
        wind_world = check_array("wind_world", wind_world, (3,))
    if f_ext_world is not None:
        f_ext_world = check_array("f_ext_world", f_ext_world, (3,))
    if tau_ext_body is not None:
        tau_ext_body = check_array("tau_ext_body", tau_ext_body, (3,))
    if vbat is not None:
        vbat = check_array("vbat", vbat, ())
    return x, w, wind_world, f_ext_world, tau_ext_body, vbat


def quad_derivative(
    x: Array,
    w: Array,
    params: QuadParams,
    wind_world: Array | None = None,
    f_ext_world: Array | None = None,
    tau_ext_body: Array | None = None,
    vbat: Array | None = None,
) -> Array:
    """State derivative (13,) of the quadcopter, with the effects of ``params.effects``.

    ``x`` (13,) state, ``w`` (4,) rotor speeds [rad/s] (clipped at 0), ``wind_world`` (3,) air velocity [m/s,
    ENU], ``f_ext_world`` (3,) external force [N, ENU], ``tau_ext_body`` (3,) external torque [N m, FLU],
    ``vbat`` battery voltage [V] (used only by the ``battery_exponent`` effect; None: ``params.v_ref``).
    """
    x, w, wind_world, f_ext_world, tau_ext_body, vbat = _check_inputs(x, w, wind_world, f_ext_world, tau_ext_body, vbat)
    xp = namespace(x, w, params, wind_world, f_ext_world, tau_ext_body, vbat)
    held = _Held(xp, w, params, wind_world, f_ext_world, tau_ext_body, vbat)
    return stack(xp, list(_derivative(_components(x, STATE_SIZE), held, params, xp)))


def normalize_state(x: Array) -> Array:
    """Renormalise the quaternion at indices 6:10 (applied after every integration step)."""
    xp = namespace(x)
    return xp.concatenate([x[:6], quat_normalize(x[6:10]), x[10:]])


def _normalize_components(s: Vec) -> Vec:
    """:func:`normalize_state` on components (q / sqrt(q . q))."""
    xp = namespace(*s)
    n = xp.sqrt(s[6] * s[6] + s[7] * s[7] + s[8] * s[8] + s[9] * s[9])
    return s[:6] + tuple(c / n for c in s[6:10]) + s[10:]


def quad_step(
    x: Array,
    w: Array,
    params: QuadParams,
    dt: Array,
    wind_world: Array | None = None,
    f_ext_world: Array | None = None,
    tau_ext_body: Array | None = None,
    vbat: Array | None = None,
    substeps: int = 1,
    method: str = "rk4",
    w_mid: Array | None = None,
    w_end: Array | None = None,
) -> Array:
    """Advance the state by ``dt`` [s] with inputs held constant (zero-order hold), or with rotor speeds that
    vary over the step.

    ``substeps`` equal steps of ``method`` ("rk4" default, or "euler"), the quaternion renormalised after each.
    Arguments as in :func:`quad_derivative`; the allocation, the LU factors of J and (without thrust-stage
    effects) A w^2 are computed once per call. ``w_mid`` / ``w_end`` (4,): the rotor speeds at t + dt/2 and
    t + dt (``w`` is then the speed at t; RK4, one substep), e.g. a motor lag's exact output at the RK4 stage
    times, which keeps the step 4th order where holding one speed over it is 1st order.
    """
    x, w, wind_world, f_ext_world, tau_ext_body, vbat = _check_inputs(x, w, wind_world, f_ext_world, tau_ext_body, vbat)
    dt = check_array("dt", dt, ())
    if not is_tracer(dt) and not float(dt) > 0.0:
        raise ValueError(f"dt must be positive [s], got {float(dt):g}")
    xp = namespace(x, w, params, dt, wind_world, f_ext_world, tau_ext_body, vbat)
    held = _Held(xp, w, params, wind_world, f_ext_world, tau_ext_body, vbat)
    stages: dict[str, Any] = {}
    for name, w_t in (("args_mid", w_mid), ("args_end", w_end)):
        if w_t is not None:
            w_t = check_array(name.replace("args", "w"), w_t, (4,))
            stages[name] = (held.with_speeds(xp, w_t, params), params, xp)
    s = integrate(_derivative, _components(x, STATE_SIZE), dt, held, params, xp, substeps=substeps, method=method,
                  normalize=_normalize_components, **stages)
    return stack(xp, list(s))


def crazyflie_pwm_to_speed(pwm: Array) -> Array:
    """Crazyflie 2.0 rotor speed [rad/s] at motor PWM ``pwm`` (0..65535): rpm = 0.2685 PWM + 4070.3 [F15]."""
    a, b = CF_PWM_TO_RPM
    return (a * pwm + b) * _RAD_S_PER_RPM


def crazyflie_speed_to_pwm(w: Array) -> Array:
    """Inverse of :func:`crazyflie_pwm_to_speed`: PWM (unclipped) for rotor speed ``w`` [rad/s]."""
    a, b = CF_PWM_TO_RPM
    return (w / _RAD_S_PER_RPM - b) / a


def make_state(
    position: Any = (0.0, 0.0, 0.0),
    velocity: Any = (0.0, 0.0, 0.0),
    euler: Any = (0.0, 0.0, 0.0),
    omega: Any = (0.0, 0.0, 0.0),
) -> Array:
    """13-state from ENU position [m], ENU velocity [m/s], zyx Euler angles (roll, pitch, yaw) [rad], body rates."""
    p = check_array("position", position, (3,))
    v = check_array("velocity", velocity, (3,))
    e = check_array("euler", euler, (3,))
    om = check_array("omega", omega, (3,))
    xp = namespace(p, v, e, om)
    return xp.concatenate([xp.asarray(p), xp.asarray(v), euler_to_quat(e[0], e[1], e[2]), xp.asarray(om)])
